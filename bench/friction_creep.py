"""How far the simulated joints creep under a constant torque below their Coulomb friction (docs/physics.md §7).

    .venv/bin/python bench/friction_creep.py

MuJoCo's dry friction (``frictionloss``) is a soft constraint: below the friction torque a joint does not stick, it
slides slowly, at a speed about proportional to the net torque and inversely to the joint's effective inertia. This
script builds the nominal arm (``sim/mjcf.py``, gravity and buoyancy off so that only the applied torque acts), applies
a torque of 30 % and 90 % of each joint's Coulomb friction to one joint at a time for 2 s from rest, and prints the
mean creep speed and the equivalent damping (torque / speed). Deterministic: no noise, no randomised plant.
"""

from __future__ import annotations

import mujoco

from reach_nnmpc.sim.mjcf import build_mjcf
from reach_nnmpc.sim.params import ArmParams

DURATION_S = 2.0
FRACTIONS = (0.3, 0.9)
POSE = (1.5, 1.5, 1.5, 1.5)  # rad, inside every joint's range


def creep_speed(params: ArmParams, joint: int, torque: float) -> float:
    """Mean speed [rad/s] of ``joint`` over DURATION_S under ``torque`` [N·m], all joints starting at rest."""
    model = mujoco.MjModel.from_xml_string(build_mjcf(params))
    model.opt.gravity[:] = 0.0  # buoyancy follows gravity (sim/mjcf.py), so both are off
    data = mujoco.MjData(model)
    data.qpos[:4] = POSE
    mujoco.mj_forward(model, data)
    start = float(data.qpos[joint])
    data.qfrc_applied[joint] = torque
    for _ in range(round(DURATION_S / model.opt.timestep)):
        mujoco.mj_step(model, data)
    return (float(data.qpos[joint]) - start) / DURATION_S


def main() -> None:
    params = ArmParams()
    print("joint  Fc [N·m]  armature [kg·m²]  torque [N·m]  creep [mrad/s]  torque/speed [N·m·s/rad]")
    for j, name in enumerate("EDCB"):
        fc = params.coulomb_friction[j]
        for fraction in FRACTIONS:
            tau = fraction * fc
            v = creep_speed(params, j, tau)
            damping = tau / v if v > 0 else float("inf")
            armature = params.total_armature[j]
            print(f"{name:>5}  {fc:8.2f}  {armature:16.4f}  {tau:12.3f}  {v * 1e3:14.2f}  {damping:24.1f}")


if __name__ == "__main__":
    main()
