"""Synthetic head motion: side-to-side sway of a seated viewer in front of the screen.

Each model is a frozen dataclass with ``head(t_ns) -> (centre, right)``: the head centre (the
midpoint between the eyes) and the unit interocular axis, in display coordinates (screen plane
z = 0, x right, y up, z towards the viewer, metres). A model is a pure function of time, so a
stream can be generated in chunks, from any start, with identical results.

Models
------
``sway``
    A sinusoid, ``x(t) = A sin(2π f t + φ)``. With A = 0.15 m and f = 0.5 Hz the peak lateral
    speed is ``2π f A`` = 0.47 m/s.
``minjerk``
    Point-to-point moves between ``-A`` and ``+A`` with the minimum-jerk profile
    ``x(τ) = x0 + (x1 - x0)(10τ³ - 15τ⁴ + 6τ⁵)``, ``τ = t / T_move``, separated by dwells. The peak
    speed is ``1.875 · 2A / T_move``.
``random``
    Band-limited random sway: a sum of K sinusoids with seeded random frequencies in
    ``[band_lo_hz, band_hi_hz]``, phases uniform, amplitudes falling as 1/f, scaled so that the
    RMS equals that of a sinusoid of amplitude A (``A/√2``).
``still``
    No motion.

With ``fixate`` (the default) the head turns to keep facing the screen centre, as a viewer
watching the object does: at 0.6 m and 0.47 m/s the yaw rate peaks near 45 °/s, the "tens of
degrees per second" of real head sway.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from tracker._checks import check_interval
from tracker._errors import TrackerInputError

__all__ = ["MOTION_MODELS", "MinJerk", "Motion", "RandomSway", "Still", "Sway", "eyes_from_head"]

_NS = 1_000_000_000


def _seconds(t_ns: np.ndarray) -> np.ndarray:
    """int64 nanoseconds to float seconds, exact in the integer part.

    Splitting off whole seconds keeps full float64 precision even for sessions hours long.
    """
    t_ns = np.asarray(t_ns, dtype=np.int64)
    sec, rem = np.divmod(t_ns, _NS)
    return sec.astype(np.float64) + rem.astype(np.float64) * 1e-9


def _phase(t_ns: np.ndarray, freq_hz: float) -> np.ndarray:
    """``2π f t`` reduced modulo 2π before it grows large, for long sessions."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    sec, rem = np.divmod(t_ns, _NS)
    # Whole seconds contribute frac(f * sec) cycles; keep that fraction exact-ish in float.
    whole = np.mod(freq_hz * sec.astype(np.float64), 1.0)
    return 2.0 * np.pi * (whole + freq_hz * rem.astype(np.float64) * 1e-9)


@dataclass(frozen=True)
class Motion:
    """Parameters shared by every model.

    Attributes
    ----------
    centre_x_m, centre_y_m, centre_z_m : float
        The rest position of the head centre. z is the viewing distance.
    fixate : bool
        Turn the head to face the screen centre (x = y = 0) while swaying.
    """

    centre_x_m: float = 0.0
    centre_y_m: float = 0.0
    centre_z_m: float = 0.6
    fixate: bool = True

    name = "base"

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float | int) and not isinstance(v, bool) and not math.isfinite(v):
                raise TrackerInputError(f"{f.name} must be finite, got {v}")
        if self.centre_z_m <= 0.05:
            raise TrackerInputError(
                f"centre_z_m must be > 0.05 m (in front of the screen), got {self.centre_z_m}")

    def lateral(self, t_ns: np.ndarray) -> np.ndarray:
        """Lateral offset from the rest position, metres, shape (N,)."""
        return np.zeros(np.shape(t_ns), dtype=np.float64)

    def head(self, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Head centre and interocular axis at times ``t_ns``.

        Returns
        -------
        centre : (N, 3) ndarray, metres
        right : (N, 3) ndarray
            Unit vector from the left eye to the right eye.
        """
        t_ns = np.asarray(t_ns, dtype=np.int64)
        x = self.centre_x_m + self.lateral(t_ns)
        n = x.shape[0]
        centre = np.empty((n, 3), dtype=np.float64)
        centre[:, 0] = x
        centre[:, 1] = self.centre_y_m
        centre[:, 2] = self.centre_z_m
        right = np.zeros((n, 3), dtype=np.float64)
        if self.fixate:
            # Facing f = -(x, 0, z)/|.|; right = f × ŷ = (z, 0, -x)/|.|.
            norm = np.hypot(centre[:, 0], centre[:, 2])
            right[:, 0] = centre[:, 2] / norm
            right[:, 2] = -centre[:, 0] / norm
        else:
            right[:, 0] = 1.0
        return centre, right


@dataclass(frozen=True)
class Sway(Motion):
    """Sinusoidal side-to-side sway ``x(t) = A sin(2π f t + φ)``."""

    amplitude_m: float = 0.15
    freq_hz: float = 0.5
    phase_deg: float = 0.0

    name = "sway"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_interval(self.amplitude_m, "amplitude_m", 0, 1, "m")
        check_interval(self.freq_hz, "freq_hz", 0, 20, "Hz", open_lo=True)

    def lateral(self, t_ns: np.ndarray) -> np.ndarray:
        return self.amplitude_m * np.sin(_phase(t_ns, self.freq_hz) + np.deg2rad(self.phase_deg))

    @property
    def peak_speed_mps(self) -> float:
        return 2 * math.pi * self.freq_hz * self.amplitude_m


@dataclass(frozen=True)
class MinJerk(Motion):
    """Minimum-jerk point-to-point moves between ``-A`` and ``+A``, with dwells."""

    amplitude_m: float = 0.15
    move_s: float = 1.0
    dwell_s: float = 0.25

    name = "minjerk"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_interval(self.amplitude_m, "amplitude_m", 0, 1, "m")
        check_interval(self.move_s, "move_s", 0.01, 60, "s")
        check_interval(self.dwell_s, "dwell_s", 0, 60, "s")

    def lateral(self, t_ns: np.ndarray) -> np.ndarray:
        t_ns = np.asarray(t_ns, dtype=np.int64)
        move_ns = round(self.move_s * _NS)
        seg_ns = move_ns + round(self.dwell_s * _NS)
        k, within = np.divmod(t_ns, seg_ns)  # exact integer segment index and offset
        tau = np.clip(within.astype(np.float64) / move_ns, 0.0, 1.0)
        s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
        # Even segments go from -A to +A, odd ones back; start at -A.
        x0 = np.where(k % 2 == 0, -self.amplitude_m, self.amplitude_m)
        return x0 + (-2.0 * x0) * s

    @property
    def peak_speed_mps(self) -> float:
        return 1.875 * 2 * self.amplitude_m / self.move_s


@dataclass(frozen=True)
class RandomSway(Motion):
    """Band-limited random sway, seeded; a sum of random sinusoids (see the module notes)."""

    amplitude_m: float = 0.15
    band_lo_hz: float = 0.1
    band_hi_hz: float = 1.0
    components: int = 24
    seed: int = 0

    name = "random"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_interval(self.amplitude_m, "amplitude_m", 0, 1, "m")
        if not 0 < self.band_lo_hz < self.band_hi_hz <= 20:
            raise TrackerInputError(
                "band_lo_hz and band_hi_hz must satisfy 0 < band_lo_hz < band_hi_hz <= 20, "
                f"got {self.band_lo_hz} and {self.band_hi_hz}"
            )
        check_interval(self.components, "components", 1, 1000)

    def _spectrum(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rng = np.random.default_rng(self.seed)
        f = rng.uniform(self.band_lo_hz, self.band_hi_hz, self.components)
        ph = rng.uniform(0, 2 * np.pi, self.components)
        a = 1.0 / f
        # RMS of sum of sinusoids = sqrt(sum a²/2); scale it to A/√2.
        a *= self.amplitude_m / math.sqrt(float(np.sum(a**2)))
        return f, a, ph

    def lateral(self, t_ns: np.ndarray) -> np.ndarray:
        f, a, ph = self._spectrum()
        t_ns = np.asarray(t_ns, dtype=np.int64)
        x = np.zeros(t_ns.shape, dtype=np.float64)
        for fk, ak, pk in zip(f, a, ph, strict=True):
            x += ak * np.sin(_phase(t_ns, float(fk)) + pk)
        return x

    @property
    def peak_speed_mps(self) -> float:
        """An upper bound: the sum of the components' peak speeds."""
        f, a, _ = self._spectrum()
        return float(np.sum(2 * np.pi * f * a))


@dataclass(frozen=True)
class Still(Motion):
    """The head at rest."""

    name = "still"


MOTION_MODELS: dict[str, type[Motion]] = {
    "sway": Sway,
    "minjerk": MinJerk,
    "random": RandomSway,
    "still": Still,
}


def eyes_from_head(
    centre: np.ndarray, right: np.ndarray, ipd_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Left and right eye positions ``centre ∓ (ipd/2)·right``, each (N, 3), metres."""
    half = 0.5 * float(ipd_m) * np.asarray(right, dtype=np.float64)
    centre = np.asarray(centre, dtype=np.float64)
    return centre - half, centre + half
