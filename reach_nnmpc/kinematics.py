"""Kinematics of the Reach Alpha 5 (joints E, D, C, B): the datasheet DH table, forward and inverse kinematics.

ROS-free and simulator-free: the simulator (``sim/``), the arm description (``urdf/alpha5.urdf.xacro``), the
controller's markers and the task-space goals all use these numbers (docs/kinematics.md §1).

Frames. Standard DH, ``T_i = Rz(θ_i + offset_i)·Tz(d_i)·Tx(a_i)·Rx(α_i)``, θ_i the angle the firmware reports.
Link frame k (k = 0..3 = E, D, C, B) is the frame that follows the ``Rz(θ_k + offset_k)`` of row k: its origin lies on
joint k's axis and its z axis is that axis; the datasheet gives each link's mass properties in it (docs/kinematics.md
§2). The *base frame* is the DH frame {0} (``base_link`` of the description); ``mount`` says how it sits in the
vehicle: upright (identity) or inverted (``Rx(π)``, hanging under the vehicle).

The tool point (TCP) is the origin of the DH end frame, 180 mm down the forearm from the elbow offset; joint B
rotates about the forearm axis, which passes through the TCP, so the tool *position* depends on E, D and C only.
Inverse kinematics is therefore closed form: a base yaw plus a planar two-link arm (docs/kinematics.md §1.3).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

_MM = 1e-3

# --- the datasheet DH table (docs/kinematics.md §1.1). Rows (d [m], θ offset [rad], a [m], α [rad]). ---------------
THETA_C = math.atan(40.0 / 145.3)
"""θc = atan(40/145.3) = 0.2686 rad: the upper arm's bend, folded into the D and C offsets."""
A1 = math.hypot(40.0, 145.3) * _MM
"""a1 = √(40² + 145.3²) mm = 150.71 mm, the shoulder-to-elbow distance."""
DH_ROWS: tuple[tuple[float, float, float, float], ...] = (
    (46.2 * _MM, math.pi, 20.0 * _MM, math.pi / 2),  # row 0: joint E (base yaw)
    (0.0, THETA_C - math.pi / 2, A1, math.pi),  # row 1: joint D (shoulder)
    (0.0, THETA_C - math.pi / 2, 20.0 * _MM, -math.pi / 2),  # row 2: joint C (elbow)
    (-180.0 * _MM, math.pi / 2, 0.0, math.pi / 2),  # row 3: joint B (wrist rotate about the forearm)
    (0.0, -math.pi / 2, 0.0, 0.0),  # row 4: fixed, the DH end frame (the TCP)
)
TCP_DISTANCE = 180.0 * _MM
"""|d3|: the TCP lies this far down the forearm axis from the elbow offset point (link B's origin). The payload
torques of docs/physics.md §5.3 use this TCP (0.1725 m from the URDF origins would change C's torque by ~5 %)."""

MOUNTS = ("upright", "inverted")


def rot_z(theta: float) -> FloatArray:
    """4×4 rotation about z."""
    c, s = math.cos(theta), math.sin(theta)
    t = np.eye(4)
    t[0, 0], t[0, 1], t[1, 0], t[1, 1] = c, -s, s, c
    return t


def dh_rest(d: float, a: float, alpha: float) -> FloatArray:
    """Tz(d)·Tx(a)·Rx(α): the part of a DH row after the joint's rotation."""
    c, s = math.cos(alpha), math.sin(alpha)
    return np.array([[1.0, 0.0, 0.0, a], [0.0, c, -s, 0.0], [0.0, s, c, d], [0.0, 0.0, 0.0, 1.0]])


def base_rotation(mount: str) -> FloatArray:
    """Vehicle-from-base transform of the mount: upright = identity, inverted = Rx(π) (base z points down)."""
    if mount == "upright":
        return np.eye(4)
    if mount == "inverted":
        return np.diag([1.0, -1.0, -1.0, 1.0])
    raise ValueError(f"mount must be 'upright' or 'inverted', not {mount!r}")


def _joint_vector(q: Sequence[float] | npt.ArrayLike) -> FloatArray:
    arr = np.asarray(q, dtype=np.float64).reshape(-1)
    if arr.shape != (4,):
        raise ValueError(f"expected 4 joint angles (E, D, C, B), got {arr.shape[0]}")
    return arr


def link_frames(q: Sequence[float] | npt.ArrayLike, mount: str = "upright") -> tuple[list[FloatArray], FloatArray]:
    """The four link frames (E, D, C, B) and the DH end frame as 4×4 transforms (in the vehicle frame of ``mount``;
    ``mount="upright"`` gives them in the base frame)."""
    angles = _joint_vector(q)
    t = base_rotation(mount)
    frames: list[FloatArray] = []
    for i in range(4):
        d, offset, a, alpha = DH_ROWS[i]
        t = t @ rot_z(angles[i] + offset)
        frames.append(t)
        t = t @ dh_rest(d, a, alpha)
    end = t @ rot_z(DH_ROWS[4][1])
    return frames, end


def forward_kinematics(q: Sequence[float] | npt.ArrayLike, mount: str = "upright") -> FloatArray:
    """4×4 pose of the DH end frame (the TCP) at joint angles ``q`` [rad]."""
    return link_frames(q, mount)[1]


def tool_position(q: Sequence[float] | npt.ArrayLike) -> FloatArray:
    """TCP position in the base frame [m]."""
    return forward_kinematics(q)[:3, 3].copy()


def arm_points(q: Sequence[float] | npt.ArrayLike) -> FloatArray:
    """The arm as a polyline in the base frame (6 × 3): base origin, the joint origins E, D, C, B, then the TCP."""
    frames, end = link_frames(q)
    return np.vstack([np.zeros(3), *(f[:3, 3] for f in frames), end[:3, 3]])


# --- inverse kinematics ----------------------------------------------------------------------------------------------
# The tool position in the base frame, from the DH rows (docs/kinematics.md §1.3):
#     p = (ρ·cos φ, ρ·sin φ, d0 + py),  φ = θ_E + π,  ρ = a0 + px,
#     (px, py) = a1·(cos β1, sin β1) + l2·(cos(β1 − β2 + δ), sin(β1 − β2 + δ)),
#     β1 = θ_D + θc − π/2,  β2 = θ_C + θc − π/2,  l2 = √(a2² + d3²),  δ = atan2(|d3|, a2):
# a yaw, then a planar two-link arm (upper arm a1; the 20 mm elbow offset and the 180 mm forearm as one link l2).
_D0, _PHI0, _A0 = DH_ROWS[0][0], DH_ROWS[0][1], DH_ROWS[0][2]
_OFF_D, _OFF_C = DH_ROWS[1][1], DH_ROWS[2][1]
_A2 = DH_ROWS[2][2]
L2 = math.hypot(_A2, TCP_DISTANCE)
"""The elbow-to-TCP distance [m] (elbow offset and forearm as one link)."""
_DELTA = math.atan2(TCP_DISTANCE, _A2)
OUTER_REACH = A1 + L2
"""The TCP's largest distance from the shoulder axis point [m] (331.8 mm)."""
INNER_REACH = abs(A1 - L2)
"""The TCP's smallest distance from the shoulder axis point [m]."""


class UnreachableError(ValueError):
    """No joint angles within the limits put the TCP at the point; the message says why."""


@dataclass(frozen=True)
class IKResult:
    q: FloatArray
    """Joint angles E, D, C, B [rad] within the limits; B is the current B (it does not move the TCP)."""
    error_m: float
    """|FK(q) − point| [m]."""


def _wrap_into(angle: float, lo: float, hi: float, tol: float) -> float | None:
    """``angle`` + 2πk inside [lo − tol, hi + tol] (clipped into [lo, hi]); the one nearest lo's side if several."""
    k = math.ceil((lo - tol - angle) / (2 * math.pi))
    candidate = angle + 2 * math.pi * k
    if candidate > hi + tol:
        return None
    return min(max(candidate, lo), hi)


def _planar_solutions(px: float, py: float) -> list[tuple[float, float]]:
    """(β1, β2) pairs that put the planar two-link tip at (px, py); [] when out of reach."""
    r2 = px * px + py * py
    cos_psi = (r2 - A1 * A1 - L2 * L2) / (2 * A1 * L2)
    if cos_psi > 1.0 + 1e-12 or cos_psi < -1.0 - 1e-12:
        return []
    cos_psi = min(1.0, max(-1.0, cos_psi))
    out = []
    for psi in {math.acos(cos_psi), -math.acos(cos_psi)}:  # ψ = δ − β2, the angle of l2 against a1
        beta1 = math.atan2(py, px) - math.atan2(L2 * math.sin(psi), A1 + L2 * math.cos(psi))
        out.append((beta1, _DELTA - psi))
    return out


def _limits(q_min: npt.ArrayLike | None, q_max: npt.ArrayLike | None) -> tuple[FloatArray, FloatArray]:
    if q_min is None or q_max is None:
        from reach_nnmpc.arm import CONTROLLED_JOINTS, joint_by_name

        specs = [joint_by_name(name) for name in CONTROLLED_JOINTS]
        lo = np.array([s.position_min for s in specs]) if q_min is None else _joint_vector(q_min)
        hi = np.array([s.position_max for s in specs]) if q_max is None else _joint_vector(q_max)
        return lo, hi
    return _joint_vector(q_min), _joint_vector(q_max)


def inverse_kinematics(point: npt.ArrayLike, current: npt.ArrayLike, q_min: npt.ArrayLike | None = None,
                       q_max: npt.ArrayLike | None = None, limit_tol: float = 1e-9,
                       position_tol: float = 1e-6) -> IKResult:
    """Joint angles within [q_min, q_max] (default: the arm's limits) that put the TCP at ``point`` (base frame,
    m), the one nearest ``current`` in joint space; B stays at the current B (clipped into its limits).

    Raises ``UnreachableError`` (a ``ValueError``) for a point outside the workspace, one whose every solution
    violates a limit, or a non-finite input.
    """
    p = np.asarray(point, dtype=np.float64).reshape(-1)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise UnreachableError(f"goal point must be 3 finite coordinates, got {np.asarray(point).tolist()}")
    now = _joint_vector(current)
    if not np.all(np.isfinite(now)):
        raise UnreachableError("current joint angles are not finite")
    lo, hi = _limits(q_min, q_max)
    b = float(np.clip(now[3], lo[3], hi[3]))
    horizontal = math.hypot(p[0], p[1])
    if horizontal < 1e-12:  # on the base axis: every yaw works, keep the current one
        yaws, radii = [float(now[0]) + _PHI0], [0.0]
    else:
        yaw = math.atan2(p[1], p[0])
        yaws, radii = [yaw, yaw + math.pi], [horizontal, -horizontal]
    py = float(p[2]) - _D0
    candidates: list[FloatArray] = []
    reachable = False
    for phi, rho in zip(yaws, radii, strict=True):
        for beta1, beta2 in _planar_solutions(rho - _A0, py):
            reachable = True
            raw = (phi - _PHI0, beta1 - _OFF_D, beta2 - _OFF_C)
            wrapped = [_wrap_into(a, float(lo[i]), float(hi[i]), limit_tol) for i, a in enumerate(raw)]
            if all(w is not None for w in wrapped):
                candidates.append(np.array([*(float(w) for w in wrapped if w is not None), b]))
    if not candidates:
        # the in-plane distance from the shoulder axis, the nearer of the two yaws
        distance = min(math.hypot(rho - _A0, py) for rho in radii)
        if not reachable:
            raise UnreachableError(
                f"point {np.round(p, 4).tolist()} m is out of the arm's reach: the TCP can only be "
                f"{INNER_REACH:.3f}-{OUTER_REACH:.3f} m from the shoulder in its vertical plane "
                f"(this point: {distance:.3f} m from the shoulder)")
        raise UnreachableError(f"point {np.round(p, 4).tolist()} m is within reach, but every arm configuration "
                               "that reaches it violates a joint limit")
    best = min(candidates, key=lambda q: float(np.sum((q - now) ** 2)))
    error = float(np.linalg.norm(tool_position(best) - p))
    if error > position_tol:  # a clipped limit (limit_tol) or a round-off; never expected beyond a few nm
        raise UnreachableError(f"point {np.round(p, 4).tolist()} m: the nearest solution misses it by "
                               f"{error * 1000:.3f} mm")
    return IKResult(q=best, error_m=error)
