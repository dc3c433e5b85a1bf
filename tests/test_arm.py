"""Tests of tracker.arm: forward kinematics, encoder counts, and the batched inverse kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tracker._errors import IKError
from tracker.arm import (
    INCH_M,
    MICROSCRIBE_3DX,
    NOMINAL_ANGLES_DEG,
    ArmModel,
    HeadMount,
    Rig,
)

RIG5 = Rig.default()
RIG6 = Rig.default(arm=MICROSCRIBE_3DX.with_roll())
H = 0.063 / 2

# ---------------------------------------------------------------------------- helpers


def _toy(alpha=(0,) * 6, a=(0,) * 6, d=(0,) * 6, beta=0.0, n_joints=5) -> ArmModel:
    return ArmModel(
        name="toy",
        alpha_deg=alpha,
        a_in=a,
        d_in=d,
        cpr=(4096,) * n_joints,
        home_counts=(0,) * n_joints,
        beta_deg=beta,
    )


def _rx(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _ry(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])


def _rz(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _tx(v):
    m = np.eye(4)
    m[0, 3] = v
    return m


def _tz(v):
    m = np.eye(4)
    m[2, 3] = v
    return m


def _reference_forward(arm: ArmModel, q) -> np.ndarray:
    """The literal product T_0 ... T_5 of elementary 4x4 matrices (independent of arm.py)."""
    T = np.eye(4)
    for i in range(6):
        theta = q[i] if i < arm.n_joints else 0.0
        link = _rx(math.radians(arm.alpha_deg[i])) @ _tx(arm.a_in[i] * INCH_M)
        if i == 2:
            link = link @ _ry(math.radians(arm.beta_deg))
        T = T @ link @ _rz(theta) @ _tz(arm.d_in[i] * INCH_M)
    return T


def _finite(lo: float, hi: float):
    # rounded, so that no drawn value is tiny enough to underflow (conftest: numpy errors raise)
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False).map(lambda v: round(v, 12))


# A head pose in the default rig's workspace: lateral sway, up/down, depth, yaw (degrees).
POSE = st.tuples(_finite(-0.25, 0.25), _finite(-0.1, 0.1), _finite(-0.1, 0.1), _finite(-30, 30))
POSES = st.lists(POSE, min_size=1, max_size=12)


def _targets(poses, viewer_z=0.6) -> tuple[np.ndarray, np.ndarray]:
    p = np.array(poses, dtype=np.float64)
    centre = np.column_stack([p[:, 0], p[:, 1], viewer_z + p[:, 2]])
    yaw = np.radians(p[:, 3])  # about world +y: +x turns to (cos, 0, -sin)
    axis = np.column_stack([np.cos(yaw), np.zeros_like(yaw), -np.sin(yaw)])
    return centre - H * axis, centre + H * axis


def _eye_error(rig: Rig, q, left, right) -> float:
    lq, rq, _ = rig.eyes(q)
    el = np.linalg.norm(lq - left, axis=-1)
    er = np.linalg.norm(rq - right, axis=-1)
    return float(max(np.max(el), np.max(er)))


# ---------------------------------------------------------------------------- forward kinematics


def test_forward_planar_two_link_by_hand():
    # Toy arm: all twists 0, a_1 = 10 in, a_2 = 5 in, d_0 = 2 in, everything else 0. By the
    # module's formula the chain is R_z(t0) D_z(d0) . D_x(a1) R_z(t1) . D_x(a2) R_z(t2)
    # . R_z(t3) . R_z(t4) . I, so, worked by hand, the tip is
    #   (a1 cos t0 + a2 cos(t0 + t1), a1 sin t0 + a2 sin(t0 + t1), d0)
    # and the rotation is R_z(t0 + t1 + t2 + t3 + t4).
    arm = _toy(a=(0, 10, 5, 0, 0, 0), d=(2, 0, 0, 0, 0, 0))
    a1, a2, d0 = 10 * 0.0254, 5 * 0.0254, 2 * 0.0254  # 0.254, 0.127, 0.0508 m
    # all zero: the links stretched out along x
    T = arm.forward(np.zeros(5))
    np.testing.assert_allclose(T, _tx(a1 + a2) @ _tz(d0), atol=1e-15)
    # t0 = 90°, t1 = -90°, t2 = 30°: link 1 along +y, link 2 back along +x, tip (a2, a1, d0)
    T = arm.forward(np.radians([90, -90, 30, 0, 0]))
    expected = np.eye(4)
    expected[:3, :3] = _rz(math.radians(30))[:3, :3]
    expected[:3, 3] = (a2, a1, d0)
    np.testing.assert_allclose(T, expected, atol=1e-15)
    np.testing.assert_allclose(T[:3, 3], (0.127, 0.254, 0.0508), atol=1e-15)


def test_forward_twist_and_beta_by_hand():
    # alpha_1 = 90°, a_2 = 10 in: T = R_x(90°) R_z(t1) D_x(a2); with t1 = 90° the point
    # (a2, 0, 0) turns to (0, a2, 0) about z and then to (0, 0, a2) about x: the link points up.
    arm = _toy(alpha=(0, 90, 0, 0, 0, 0), a=(0, 0, 10, 0, 0, 0))
    tip = arm.forward(np.radians([0, 90, 0, 0, 0]))[:3, 3]
    np.testing.assert_allclose(tip, (0, 0, 0.254), atol=1e-15)
    # beta = 30° on link 2 with d_2 = 10 in: T_2 = R_y(30°) D_z(d2), tip = d2 (sin 30°, 0, cos 30°)
    arm = _toy(d=(0, 0, 10, 0, 0, 0), beta=30.0)
    tip = arm.forward(np.zeros(5))[:3, 3]
    np.testing.assert_allclose(tip, (0.127, 0, 0.254 * math.sqrt(3) / 2), atol=1e-15)


def test_forward_3dx_at_zero_angles():
    # At zero angles, with the twists rounded to (0, 90, 0, 90, -90, -90) degrees, following the
    # frames link by link (R_x(90°) turns y into z and z into -y; R_x(-90°) the other way):
    #   every a_i lies along base x, d1, d2 and d4 along base -y, d3 along -z, d0 and d5 along z,
    # so the stylus hangs straight down with its tip at
    #   x = a1 + a2 + a3 + a4 + a5 = 0.960 + 10.256 + 0.533 - 0.401 + 0.399 = 11.747 in
    #   y = -(d1 + d2 + d4) = 0.878 + 0.003 - 0.320 = 0.561 in
    #   z = d0 - d3 + d5 = 8.300 - 9.244 - 5.274 = -6.218 in.
    # The calibrated twists differ from those by at most 0.25° summed along the chain, over
    # levers of at most 0.4 m: under 2 mm.
    T = MICROSCRIBE_3DX.forward(np.zeros(5))
    np.testing.assert_allclose(T[:3, 3], np.array([11.747, 0.561, -6.218]) * 0.0254, atol=2e-3)
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=0.01)


@settings(max_examples=50, deadline=None)
@given(st.lists(_finite(-7.0, 7.0), min_size=6, max_size=6), _finite(-2.0, 2.0))
def test_forward_matches_product_of_elementary_transforms(q, beta):
    for arm in (
        MICROSCRIBE_3DX,
        MICROSCRIBE_3DX.with_roll(),
        ArmModel(
            name="beta",
            alpha_deg=MICROSCRIBE_3DX.alpha_deg,
            a_in=MICROSCRIBE_3DX.a_in,
            d_in=MICROSCRIBE_3DX.d_in,
            cpr=MICROSCRIBE_3DX.cpr,
            home_counts=MICROSCRIBE_3DX.home_counts,
            beta_deg=beta,
        ),
    ):
        angles = np.array(q[: arm.n_joints])
        np.testing.assert_allclose(
            arm.forward(angles), _reference_forward(arm, angles), rtol=0, atol=1e-14
        )


def test_forward_batched_equals_per_sample():
    rng = np.random.default_rng(7)
    for arm in (MICROSCRIBE_3DX, MICROSCRIBE_3DX.with_roll()):
        q = rng.uniform(-4, 4, (17, arm.n_joints))
        batch = arm.forward(q)
        assert batch.shape == (17, 4, 4)
        assert batch.dtype == np.float64
        for k in range(len(q)):
            single = arm.forward(q[k])
            assert single.shape == (4, 4)
            np.testing.assert_allclose(batch[k], single, rtol=0, atol=1e-15)
        R = batch[:, :3, :3]
        identity = np.broadcast_to(np.eye(3), R.shape)
        np.testing.assert_allclose(R @ R.transpose(0, 2, 1), identity, atol=1e-14)
        np.testing.assert_array_equal(batch[:, 3], np.broadcast_to([0, 0, 0, 1.0], (17, 4)))
        assert arm.forward(np.zeros((0, arm.n_joints))).shape == (0, 4, 4)


def test_forward_rejects_bad_shapes():
    with pytest.raises(ValueError, match="angles"):
        MICROSCRIBE_3DX.forward(np.zeros(6))
    with pytest.raises(ValueError, match="angles"):
        MICROSCRIBE_3DX.forward(np.zeros((2, 3, 5)))
    with pytest.raises(ValueError, match="angles"):
        MICROSCRIBE_3DX.forward([0, 0, np.nan, 0, 0])


def test_model_units_and_roll():
    arm = MICROSCRIBE_3DX
    assert arm.n_joints == 5
    np.testing.assert_allclose(arm.d_m[5], -5.274 * 0.0254, rtol=1e-15)
    np.testing.assert_allclose(arm.a_m, np.array(arm.a_in) * 0.0254, rtol=1e-15)
    roll = arm.with_roll()
    assert roll.n_joints == 6
    assert roll.cpr == (*arm.cpr, 4096)
    assert roll.with_roll() is roll
    with pytest.raises(ValueError, match="cpr"):
        roll.with_roll(cpr=1024)
    q = np.random.default_rng(3).uniform(-3, 3, (9, 5))
    np.testing.assert_allclose(
        roll.forward(np.column_stack([q, np.zeros(9)])), arm.forward(q), atol=1e-15
    )


def test_home_pose_puts_the_stylus_in_front_of_the_base():
    arm = MICROSCRIBE_3DX
    assert arm.home_counts == (0, 3641, -1593, 0, -114)
    np.testing.assert_array_equal(arm.angles_to_counts(arm.home_angles), arm.home_counts)
    T = arm.forward(arm.home_angles)
    x, _, z = T[:3, 3]
    assert 0.05 < x < 0.2  # in front of the base axis
    assert 0.0 < z < 0.2  # above the base plate
    assert T[2, 2] > 0.99  # stylus vertical, tip down


# ---------------------------------------------------------------------------- counts


ODD = ArmModel(
    name="odd",
    alpha_deg=(0,) * 6,
    a_in=(0,) * 6,
    d_in=(0,) * 6,
    cpr=(10000, 3, 65535, 1, 4095, 7),
    home_counts=(0,) * 6,
)


@settings(max_examples=200, deadline=None)
@given(
    st.sampled_from([MICROSCRIBE_3DX, MICROSCRIBE_3DX.with_roll(), ODD]),
    st.lists(st.integers(-(2**50), 2**50), min_size=6, max_size=60),
)
def test_counts_angles_counts_is_exact(arm, values):
    j = arm.n_joints
    counts = np.array(values[: len(values) // j * j], dtype=np.int64).reshape(-1, j)
    angles = arm.counts_to_angles(counts)
    assert angles.dtype == np.float64
    back = arm.angles_to_counts(angles)
    assert back.dtype == np.int64
    np.testing.assert_array_equal(back, counts)


def test_counts_to_angles_values():
    arm = MICROSCRIBE_3DX
    counts = np.array([[4096, -8192, 8192 * 3 + 2048, -4096 * 5, 1]])
    expected = [
        [math.pi / 2, -math.pi, 6 * math.pi + math.pi / 2, -10 * math.pi, 2 * math.pi / 4096]
    ]
    np.testing.assert_allclose(arm.counts_to_angles(counts), expected, rtol=1e-15)
    assert arm.counts_to_angles(counts[0]).shape == (5,)
    with pytest.raises(ValueError, match="counts"):
        arm.counts_to_angles(np.zeros((2, 4), dtype=np.int64))


@settings(max_examples=100, deadline=None)
@given(st.integers(-(2**40), 2**40), _finite(-0.49, 0.49))
def test_angles_to_counts_rounds_to_nearest(k, frac):
    arm = MICROSCRIBE_3DX
    angles = (k + frac) * arm.radians_per_count
    np.testing.assert_array_equal(arm.angles_to_counts(angles), np.full(5, k))


# ---------------------------------------------------------------------------- the default rig


@pytest.mark.parametrize("arm_rig", [RIG5, RIG6], ids=["5-joint", "6-joint"])
def test_default_rig_places_the_head(arm_rig):
    rig = arm_rig
    left, right, centre = rig.eyes(rig.nominal_angles)
    np.testing.assert_allclose(centre, (0, 0, 0.6), atol=1e-12)
    np.testing.assert_allclose(left, (-H, 0, 0.6), atol=1e-12)
    np.testing.assert_allclose(right, (H, 0, 0.6), atol=1e-12)
    np.testing.assert_allclose(
        rig.nominal_angles, np.radians(NOMINAL_ANGLES_DEG + (0.0,) * (rig.arm.n_joints - 5))
    )
    B = np.array(rig.base_to_world)
    np.testing.assert_allclose(B[:3, :3].T @ B[:3, :3], np.eye(3), atol=1e-12)
    assert B[1, 2] > math.cos(math.radians(0.5))  # the base stands (nearly) upright
    assert B[2, 3] > 0.6  # behind the viewer's head


def test_default_rig_options():
    rig = Rig.default(ipd_m=0.07, viewer_z_m=0.9)
    left, right, _ = rig.eyes(rig.nominal_angles)
    np.testing.assert_allclose(left, (-0.035, 0, 0.9), atol=1e-12)
    np.testing.assert_allclose(right, (0.035, 0, 0.9), atol=1e-12)
    assert rig.mount.ipd_m == 0.07


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(11)
    for rig in (RIG5, RIG6):
        q = np.array(rig.nominal_angles) + rng.uniform(-0.5, 0.5, (4, rig.arm.n_joints))
        J = rig.jacobian(q)
        assert J.shape == (4, 6, rig.arm.n_joints)
        assert rig.jacobian(q[0]).shape == (6, rig.arm.n_joints)
        step = 1e-6
        for i in range(rig.arm.n_joints):
            dq = np.zeros(rig.arm.n_joints)
            dq[i] = step
            lp, rp, cp = rig.eyes(q + dq)
            lm, rm, cm = rig.eyes(q - dq)
            dc = (cp - cm) / (2 * step)
            du = ((rp - lp) - (rm - lm)) / (2 * step) / rig.mount.ipd_m
            np.testing.assert_allclose(J[:, :3, i], dc, atol=1e-8)
            np.testing.assert_allclose(J[:, 3:, i], du, atol=1e-8)


def test_eyes_from_counts_and_shapes():
    counts = np.array([[100, 3000, -1000, 1024, 50], [0, 3641, -1593, 0, -114]])
    got = RIG5.eyes_from_counts(counts)
    want = RIG5.eyes(MICROSCRIBE_3DX.counts_to_angles(counts))
    for g, w in zip(got, want, strict=True):
        assert g.shape == (2, 3)
        np.testing.assert_array_equal(g, w)
    left, right, centre = RIG5.eyes(np.zeros(5))
    assert left.shape == right.shape == centre.shape == (3,)
    np.testing.assert_allclose(np.linalg.norm(right - left), 0.063, rtol=1e-12)


# ---------------------------------------------------------------------------- inverse kinematics


@settings(max_examples=100, deadline=None)
@given(POSES)
def test_ik_then_fk_reaches_the_eyes(poses):
    left, right = _targets(poses)
    q = RIG5.angles_from_eyes(left, right)
    assert q.shape == (len(poses), 5)
    err = _eye_error(RIG5, q, left, right)
    assert err <= 0.05e-3  # the requirement
    assert err <= 2e-9  # what the solver achieves (tol_m = 1e-9)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.lists(_finite(-0.3, 0.3), min_size=5, max_size=5), min_size=1, max_size=12))
def test_fk_then_ik_recovers_the_angles(offsets):
    q_true = np.array(RIG5.nominal_angles) + np.array(offsets)
    left, right, _ = RIG5.eyes(q_true)
    q = RIG5.angles_from_eyes(left, right, tol_m=1e-12)
    np.testing.assert_allclose(q, q_true, rtol=0, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(POSES)
def test_quantised_round_trip_within_half_a_count(poses):
    # Bound. IK gives angles t* with eye(t*) within tol = 1e-9 m of the targets. Rounding to
    # counts moves joint i by |d_i| <= s_i / 2 = pi / cpr_i. By Taylor's theorem
    #   eye(t* + d) - eye(t*) = J d + r,   |J d| <= sum_i |J_i| pi / cpr_i,
    # with J_i the eye's column (centre ± ipd/2 axis). The second derivatives of a point
    # carried by revolute joints, z_i x (z_j x (p - o_j)), are bounded by the distance of the
    # point from a joint origin, at most Rmax = sum(|a|) + sum(|d|) + |offset| + ipd/2, so
    #   |r| <= Rmax / 2 * (sum_i pi / cpr_i)**2.
    rig = RIG5
    left, right = _targets(poses)
    counts = rig.counts_from_eyes(left, right)
    assert counts.dtype == np.int64
    q_star = rig.angles_from_eyes(left, right)
    np.testing.assert_array_equal(counts, rig.arm.angles_to_counts(q_star))
    lq, rq, _ = rig.eyes_from_counts(counts)

    half = math.pi / np.array(rig.arm.cpr, dtype=np.float64)
    J = rig.jacobian(q_star)  # (N, 6, J)
    rmax = (
        np.abs(rig.arm.a_m).sum()
        + np.abs(rig.arm.d_m).sum()
        + np.linalg.norm(rig.mount.offset_m)
        + rig.mount.ipd_m / 2
    )
    second = rmax / 2 * half.sum() ** 2
    for sign, target, got in ((-1, left, lq), (1, right, rq)):
        J_eye = J[:, :3] + sign * H * J[:, 3:]
        bound = np.linalg.norm(J_eye, axis=1) @ half + second + 1e-9
        err = np.linalg.norm(got - target, axis=1)
        assert np.all(err <= bound)
        assert np.all(bound < 1e-3)  # and the bound itself is under a millimetre


@settings(max_examples=100, deadline=None)
@given(POSES)
def test_six_joint_rig_round_trips_and_keeps_roll_near_q0(poses):
    left, right = _targets(poses)
    q = RIG6.angles_from_eyes(left, right)
    assert q.shape == (len(poses), 6)
    assert _eye_error(RIG6, q, left, right) <= 2e-9
    assert np.all(np.abs(q[:, 5] - RIG6.nominal_angles[5]) < math.radians(3))
    # from a start with the roll turned away, the roll stays near that start
    q0 = np.array(RIG6.nominal_angles)
    q0[5] = 0.4
    q = RIG6.angles_from_eyes(left, right, q0)
    assert _eye_error(RIG6, q, left, right) <= 2e-9
    assert np.all(np.abs(q[:, 5] - 0.4) < math.radians(5))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.lists(_finite(-0.3, 0.3), min_size=6, max_size=6), min_size=1, max_size=12))
def test_six_joint_fk_then_ik_reproduces_the_eyes(offsets):
    q_true = np.array(RIG6.nominal_angles) + np.array(offsets)
    left, right, _ = RIG6.eyes(q_true)
    q = RIG6.angles_from_eyes(left, right)
    assert _eye_error(RIG6, q, left, right) <= 2e-9
    # starting at the answer needs no step at all
    np.testing.assert_array_equal(RIG6.angles_from_eyes(left, right, q_true), q_true)


def test_ik_unreachable_target_names_the_sample():
    left, right = _targets([(0, 0, 0, 0), (0.1, 0, 0, 10), (0, 0, 2.4, 0), (0, 0, 0, 0)])
    with pytest.raises(IKError, match=r"sample 2\b.* mm") as info:
        RIG5.angles_from_eyes(left, right)
    assert "1 of 4" in str(info.value)
    far_left, far_right = _targets([(3.0, 0, 0, 0)])
    with pytest.raises(IKError, match=r"sample 0\b"):
        RIG6.angles_from_eyes(far_left[0], far_right[0])
    with pytest.raises(IKError, match=r"sample 0\b"):
        RIG5.counts_from_eyes(far_left, far_right)


def test_ik_q0_broadcasts_and_shapes():
    left, right = _targets([(0.2, 0.05, -0.05, 20), (-0.2, -0.05, 0.05, -20)])
    q0 = np.array(RIG5.nominal_angles)
    a = RIG5.angles_from_eyes(left, right, q0)
    b = RIG5.angles_from_eyes(left, right, np.tile(q0, (2, 1)))
    c = RIG5.angles_from_eyes(left, right)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)
    single = RIG5.angles_from_eyes(left[1], right[1])
    assert single.shape == (5,)
    np.testing.assert_allclose(single, a[1], atol=1e-9)
    assert RIG5.angles_from_eyes(np.zeros((0, 3)), np.zeros((0, 3))).shape == (0, 5)


def test_ik_rejects_bad_inputs():
    left, right = _targets([(0, 0, 0, 0), (0.1, 0, 0, 0)])
    with pytest.raises(ValueError, match="left"):
        RIG5.angles_from_eyes(left[:, :2], right)
    bad = right.copy()
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match="right"):
        RIG5.angles_from_eyes(left, bad)
    with pytest.raises(ValueError, match="left and right"):
        RIG5.angles_from_eyes(left, right[:1])
    with pytest.raises(ValueError, match="coincide at sample 1"):
        RIG5.angles_from_eyes(left, np.vstack([right[0], left[1]]))
    with pytest.raises(ValueError, match="q0"):
        RIG5.angles_from_eyes(left, right, np.zeros(6))
    with pytest.raises(ValueError, match="q0"):
        RIG5.angles_from_eyes(left, right, np.zeros((3, 5)))
    with pytest.raises(ValueError, match="tol_m"):
        RIG5.angles_from_eyes(left, right, tol_m=-1.0)
    with pytest.raises(ValueError, match="max_iter"):
        RIG5.angles_from_eyes(left, right, max_iter=0)


# ---------------------------------------------------------------------------- configuration


def _arm(**changes):
    fields = {
        "name": "x",
        "alpha_deg": MICROSCRIBE_3DX.alpha_deg,
        "a_in": MICROSCRIBE_3DX.a_in,
        "d_in": MICROSCRIBE_3DX.d_in,
        "cpr": MICROSCRIBE_3DX.cpr,
        "home_counts": MICROSCRIBE_3DX.home_counts,
    }
    fields.update(changes)
    return ArmModel(**fields)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"alpha_deg": (0, 90, 0, 90, -90)}, "alpha_deg"),
        ({"a_in": (0, 1, 2, 3, 4, math.nan)}, "a_in"),
        ({"d_in": (0,) * 7}, "d_in"),
        ({"cpr": (16384, 0, 8192, 4096, 4096)}, "cpr"),
        ({"cpr": (16384, 16384, 8192, 4096.0, 4096)}, "cpr"),
        ({"cpr": (16384, 16384, 8192, 4096)}, "cpr"),
        ({"home_counts": (0, 0, 0, 0)}, "home_counts"),
        ({"home_counts": (0, 0, 0, 0, 0.5)}, "home_counts"),
        ({"beta_deg": math.inf}, "beta_deg"),
        ({"name": 3}, "name"),
    ],
)
def test_arm_model_rejects_bad_fields(changes, field):
    with pytest.raises(ValueError, match=rf"ArmModel\.{field}"):
        _arm(**changes)


def test_arm_model_accepts_lists_and_six_joints():
    alpha = list(MICROSCRIBE_3DX.alpha_deg)
    arm = _arm(alpha_deg=alpha, cpr=[1, 2, 3, 4, 5, 6], home_counts=np.arange(6))
    assert arm.n_joints == 6
    assert isinstance(arm.alpha_deg, tuple)
    assert arm.home_counts == (0, 1, 2, 3, 4, 5)
    same = _arm(alpha_deg=tuple(alpha), cpr=(1, 2, 3, 4, 5, 6), home_counts=(0, 1, 2, 3, 4, 5))
    assert arm == same
    assert hash(arm) == hash(same)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"offset_m": (0, 0, 0), "right_axis": (1, 0, 0), "ipd_m": -0.01}, "ipd_m"),
        ({"offset_m": (0, 0, 0), "right_axis": (1, 0, 0), "ipd_m": 0.0}, "ipd_m"),
        ({"offset_m": (0, 0, 0), "right_axis": (1, 0, 0), "ipd_m": 0.2}, "ipd_m"),
        ({"offset_m": (0, 0, 0), "right_axis": (0, 0, 0)}, "right_axis"),
        ({"offset_m": (0, 0, 0), "right_axis": (1, 0)}, "right_axis"),
        ({"offset_m": (0, 0), "right_axis": (1, 0, 0)}, "offset_m"),
        ({"offset_m": (0, math.inf, 0), "right_axis": (1, 0, 0)}, "offset_m"),
    ],
)
def test_head_mount_rejects_bad_fields(kwargs, field):
    with pytest.raises(ValueError, match=rf"HeadMount\.{field}"):
        HeadMount(**kwargs)


def test_head_mount_normalises_the_axis():
    mount = HeadMount(offset_m=(0, 0, -0.1), right_axis=(0, 3, 4))
    assert mount.right_axis == pytest.approx((0, 0.6, 0.8))
    assert mount.ipd_m == 0.063


@pytest.mark.parametrize(
    "matrix",
    [
        2.0 * np.eye(4),
        np.diag([1.0, 1.0, -1.0, 1.0]),  # a reflection
        np.eye(3),
        np.array(_rz(0.3)) + np.array([[0, 0.01, 0, 0], [0] * 4, [0] * 4, [0] * 4]),
        np.vstack([np.eye(4)[:3], [0, 0, 0.1, 1]]),
        np.full((4, 4), np.nan),
    ],
    ids=["scaled", "reflection", "3x3", "shear", "bottom-row", "nan"],
)
def test_rig_rejects_non_rigid_base_to_world(matrix):
    with pytest.raises(ValueError, match=r"Rig\.base_to_world"):
        Rig(arm=MICROSCRIBE_3DX, mount=RIG5.mount, base_to_world=matrix)


def test_rig_fields():
    rig = Rig(arm=MICROSCRIBE_3DX, mount=RIG5.mount, base_to_world=_rz(0.5))
    assert isinstance(rig.base_to_world, tuple)
    assert len(rig.base_to_world) == 4
    np.testing.assert_allclose(rig.nominal_angles, np.radians(NOMINAL_ANGLES_DEG))
    assert rig == Rig(arm=MICROSCRIBE_3DX, mount=RIG5.mount, base_to_world=_rz(0.5))
    with pytest.raises(ValueError, match=r"Rig\.nominal_angles"):
        Rig(MICROSCRIBE_3DX, RIG5.mount, np.eye(4), nominal_angles=(0.0,) * 6)
    with pytest.raises(TypeError, match="arm"):
        Rig(arm="3dx", mount=RIG5.mount, base_to_world=np.eye(4))
    with pytest.raises(ValueError, match="ipd_m"):
        Rig.default(ipd_m=-0.063)
