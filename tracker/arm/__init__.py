r"""Kinematics of a MicroScribe-like articulated arm used as a head tracker.

The arm is a serial chain of six links in the *modified* (Craig) Denavit–Hartenberg convention
used by Immersion's MicroScribe SDK. Five joints are actuated (base yaw, shoulder, elbow, forearm
roll, wrist); an optional sixth joint rolls the stylus about its own axis. The viewer's head is
clamped to the stylus, so the stylus frame carries the two eyes (:class:`HeadMount`), and a rigid
transform places the arm's base in display coordinates (:class:`Rig`).

:class:`ArmModel` turns encoder counts into joint angles and joint angles into the stylus frame
(forward kinematics); :class:`Rig` turns joint angles into eye positions and eye positions back
into joint angles (batched inverse kinematics).

Notes
-----
Link :math:`i` (0-based) contributes the homogeneous transform

.. math::

    T_i = R_x(\alpha_i)\, D_x(a_i)\, R_z(\theta_i)\, D_z(d_i),

where :math:`R_x, R_y, R_z` rotate about, and :math:`D_x, D_z` translate along, the current
axes. Link 2 (the elbow, whose axis is nominally parallel to the shoulder's) carries a
calibration angle :math:`\beta` about its intermediate :math:`y` axis:

.. math::

    T_2 = R_x(\alpha_2)\, D_x(a_2)\, R_y(\beta)\, R_z(\theta_2)\, D_z(d_2).

The stylus frame in base coordinates is :math:`T = T_0 T_1 \cdots T_5`; its origin is the stylus
tip. A model always holds six link rows; when only five joints are actuated the last row is a
fixed link with :math:`\theta_5 = 0`, which still carries the stylus (:math:`d_5`). Joint
:math:`i` turns about the :math:`z` axis of :math:`F_i = T_0 \cdots T_i`, through the origin of
:math:`F_i`.

Lengths are given in inches, as in the SDK's calibration tables, and reported in metres
(1 in = 0.0254 m exactly). An encoder count :math:`k` of joint :math:`i` is the angle
:math:`\theta_i = 2\pi k / \mathrm{cpr}_i` (the SDK's ``JOINT_RADIANS_FACTOR``, :math:`2\pi` over
the counter's modulus).

Modules
-------
:mod:`tracker.arm.model` (:class:`ArmModel`, encoder counts and forward kinematics, and
:data:`MICROSCRIBE_3DX`), :mod:`tracker.arm.rig` (:class:`HeadMount` and :class:`Rig`: eye
positions, the Jacobian and the inverse-kinematics entry points) and :mod:`tracker.arm.ik`
(the batched Levenberg–Marquardt solver). Every public name is importable from
``tracker.arm``.
"""

from tracker.arm.model import INCH_M, MICROSCRIBE_3DX, N_LINKS, ArmModel
from tracker.arm.rig import (
    DEFAULT_MOUNT_OFFSET_M,
    DEFAULT_RIGHT_AXIS,
    NOMINAL_ANGLES_DEG,
    HeadMount,
    Rig,
)

__all__ = [
    "DEFAULT_MOUNT_OFFSET_M",
    "DEFAULT_RIGHT_AXIS",
    "INCH_M",
    "MICROSCRIBE_3DX",
    "NOMINAL_ANGLES_DEG",
    "N_LINKS",
    "ArmModel",
    "HeadMount",
    "Rig",
]
