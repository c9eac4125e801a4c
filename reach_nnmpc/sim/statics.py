"""Restoring torques g(q) − b(q) by hand (numpy, over reach_nnmpc.kinematics), independently of MuJoCo.

Used by the physics tests to check the MJCF model (:mod:`reach_nnmpc.sim.mjcf`) and by anyone who wants a
gravity-and-buoyancy feed-forward. Frames as in docs/physics.md §2.1: link k's COM and COB are given in the frame
that follows the ``Rz(θ + offset)`` of DH row k-1 (standard DH, §1.2). The payload is a point load at its COM (weight
and buoyancy), given in the TCP frame of :mod:`reach_nnmpc.sim.payloads`. ``gravity`` (a vector in the vehicle
frame) replaces the default (0, 0, −g), e.g. the apparent gravity of a moving base (``sim/base_motion.py``): weight
and buoyancy both act along it.

Sign convention: :func:`holding_torque` is the torque the joints must apply at rest, τ = g(q) − b(q), the §5.3
table's quantity (positive at r1 for the shoulder D, upright mount).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from reach_nnmpc.kinematics import TCP_DISTANCE, link_frames
from reach_nnmpc.sim.params import ArmParams
from reach_nnmpc.sim.payloads import Payload


def _point_loads(
    q: Sequence[float] | np.ndarray, params: ArmParams, payload: Payload | None, mount: str
) -> tuple[list[np.ndarray], list[tuple[int, np.ndarray, float]]]:
    """Frames, and (link index, world point, signed mass: + weight / − buoyancy) of every load."""
    frames, _ = link_frames(q, mount)
    loads: list[tuple[int, np.ndarray, float]] = []
    rho = params.water_density
    for i, frame in enumerate(frames):
        rot, origin = frame[:3, :3], frame[:3, 3]
        loads.append((i, rot @ np.asarray(params.link_com[i]) + origin, params.link_mass[i]))
        loads.append((i, rot @ np.asarray(params.link_cob[i]) + origin, -rho * params.link_volume[i]))
    if payload is not None:
        x, y, z = payload.com_offset
        local = np.array([x, -y, -TCP_DISTANCE - z])  # TCP frame = Rx(π) at z = −180 mm in link B's frame
        wrist = frames[3]
        loads.append((3, wrist[:3, :3] @ local + wrist[:3, 3], payload.mass - rho * payload.volume))
    return frames, loads


def holding_torque(
    q: Sequence[float] | np.ndarray,
    params: ArmParams | None = None,
    payload: Payload | None = None,
    mount: str | None = None,
    gravity: Sequence[float] | np.ndarray | None = None,
) -> np.ndarray:
    """τ = g(q) − b(q) [N·m] for E, D, C, B: the static torque that holds the arm (and payload) at rest at ``q``.
    For the arm in air pass params with ``water_density=0``; ``gravity`` [m/s², vehicle frame] defaults to
    (0, 0, −params.gravity)."""
    params = params if params is not None else ArmParams.nominal()
    mount = mount if mount is not None else params.mount
    frames, loads = _point_loads(q, params, payload, mount)
    gravity = np.array([0.0, 0.0, -params.gravity]) if gravity is None else np.asarray(gravity, dtype=float)
    tau = np.zeros(4)
    for j, frame in enumerate(frames):
        axis, origin = frame[:3, 2], frame[:3, 3]
        for link, point, mass in loads:
            if link >= j:  # a load on link j or beyond acts on joint j
                tau[j] -= float(np.cross(axis, point - origin) @ (mass * gravity))
    return tau


def potential_energy(
    q: Sequence[float] | np.ndarray, params: ArmParams | None = None, payload: Payload | None = None,
    mount: str | None = None,
) -> float:
    """Potential energy of gravity minus buoyancy [J] (zero at the base origin height)."""
    params = params if params is not None else ArmParams.nominal()
    mount = mount if mount is not None else params.mount
    _, loads = _point_loads(q, params, payload, mount)
    return float(sum(mass * params.gravity * point[2] for _, point, mass in loads))
