"""Psychometric functions: threshold, monotonicity, asymptotes, inverse."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocols import P_TWO_DOWN_ONE_UP, PsychometricFunction, psychometric
from protocols.psychometric import FUNCTIONS, inverse

fin = dict(allow_nan=False, allow_infinity=False)


@pytest.mark.parametrize("fn", FUNCTIONS)
def test_threshold_is_the_707_point(fn):
    for lapse in (0.0, 0.02):
        assert psychometric(15.0, 15.0, 3.5 if fn == "weibull" else 0.4, function=fn,
                            lapse=lapse) == pytest.approx(P_TWO_DOWN_ONE_UP, abs=1e-12)
    assert abs(P_TWO_DOWN_ONE_UP**2 - 0.5) < 1e-15


@given(fn=st.sampled_from(FUNCTIONS), t=st.floats(0.5, 60, **fin), b=st.floats(0.05, 8, **fin),
       lapse=st.floats(0, 0.06, **fin), xs=st.lists(st.floats(-50, 200, **fin), min_size=2,
                                                  max_size=30))
def test_monotonic_bounded_and_invertible(fn, t, b, lapse, xs):
    x = np.sort(np.array(xs))
    p = psychometric(x, t, b, function=fn, lapse=lapse)
    assert np.all(np.diff(p) >= -1e-15)
    assert np.all((p >= 0.5 - 1e-15) & (p <= 1 - lapse + 1e-15))
    inner = p[(p > 0.5 + 1e-6) & (p < 1 - lapse - 1e-6)]
    back = inverse(inner, t, b, function=fn, lapse=lapse)
    np.testing.assert_allclose(psychometric(back, t, b, function=fn, lapse=lapse), inner,
                               atol=1e-9)


def test_guess_and_lapse_asymptotes_and_object():
    f = PsychometricFunction(15.0, 3.5, lapse=0.04)
    assert float(f(0.0)) == 0.5
    assert float(f(1e6)) == pytest.approx(0.96)
    assert float(f.inverse(P_TWO_DOWN_ONE_UP)) == pytest.approx(15.0)
    assert np.isnan(f.inverse(0.99))
    assert "weibull" in repr(f)


@pytest.mark.parametrize(("kw", "msg"), [
    ({"function": "probit"}, "weibull, logistic, normal"), ({"slope": 0}, "slope"),
    ({"lapse": 0.6}, "lapse"), ({"threshold": -1.0}, "Weibull threshold"),
    ({"p_threshold": 0.4}, "p_threshold"),
])
def test_bad_parameters_name_the_field(kw, msg):
    args = {"threshold": 15.0, "slope": 3.5, **kw}
    t = args.pop("threshold")
    b = args.pop("slope")
    with pytest.raises(ValueError, match=msg):
        psychometric(1.0, t, b, **args)
