"""One case of the control benchmark, period by period: what the NNMPC and its estimator do (docs/tuning.md, round 4).

    .venv/bin/python bench/trace_case.py --seed 35 --case 83 [--joint E] [--every 4] \\
        [--config '{"disturbance_gain_max": 3.0}'] [--base-motion]

Runs case ``--case`` of a seed's draw (the same case ``reach-nnmpc bench control --seed S`` runs at that index) in
the tier-2 loop and prints the case (payload class, mount, step, the 2 % bands, the plant's friction), the
the plant's armature, no-load speed and current dead-band, the holding torque at the target and its slope along
each joint's own axis (negative: gravity pushes the joint away from the target, like an inverted pendulum), the
per-joint settling times and overshoot, then every ``--every``-th period: the error to the target in bands
((r − q) / band, so |·| ≤ 1 is inside), the measured velocity, the command, the disturbance estimate d̂, the input
gain ĝ and the damping β̂ — of every joint, or of ``--joint`` (E, D, C or B) alone.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from reach_nnmpc.loop.bench_cases import draw_cases
from reach_nnmpc.loop.benchmark import ControllerSpec, build_policy, run_case
from reach_nnmpc.loop.closed_loop import MPCPolicy, StepInfo
from reach_nnmpc.mpc.config import MPCConfig, fields_from_json
from reach_nnmpc.mpc.metrics import settling_band
from reach_nnmpc.sim.mujoco_arm import MujocoArm

JOINTS = "EDCB"


class RecordingPolicy:
    """The benchmark's NNMPC policy, keeping d̂, ĝ and β̂ after every solve."""

    def __init__(self, policy: MPCPolicy) -> None:
        self.policy = policy
        self.name = policy.name
        self.estimates: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def reset(self) -> None:
        self.policy.reset()
        self.estimates.clear()

    def __call__(self, t: float, q: np.ndarray, dq: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, StepInfo]:
        out = self.policy(t, q, dq, r)
        memory = self.policy.controller.memory
        self.estimates.append((memory.disturbance.copy(), memory.disturbance_gain.copy(),
                               self.policy.controller.damping.copy()))
        return out


def _fmt(values: np.ndarray, digits: int) -> str:
    return " ".join(f"{v:+.{digits}f}" for v in np.atleast_1d(values))


def holding_torque_and_slope(arm: MujocoArm, q: np.ndarray, step: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """The static holding torque at ``q`` and, per joint, its central difference along that joint."""
    hold = np.asarray(arm.holding_torque(q), dtype=float)
    slope = np.empty(q.size)
    for j in range(q.size):
        e = np.zeros(q.size)
        e[j] = step
        slope[j] = (arm.holding_torque(q + e)[j] - arm.holding_torque(q - e)[j]) / (2 * step)
    return hold, slope


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0] if __doc__ else None)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--case", type=int, required=True, help="index in the seed's draw (0-based)")
    ap.add_argument("--joint", choices=list(JOINTS), default=None)
    ap.add_argument("--every", type=int, default=1, help="print every k-th period")
    ap.add_argument("--config", default="{}", help="JSON object of MPCConfig fields over the packaged defaults")
    ap.add_argument("--base-motion", action="store_true")
    args = ap.parse_args(argv)
    config = MPCConfig(**fields_from_json(json.loads(args.config)))
    cases, _ = draw_cases(args.seed, args.case + 1, config.u_min, config.u_max, args.base_motion)
    case = cases[args.case]
    built = build_policy(case, ControllerSpec("nnmpc", "nnmpc", config))
    assert isinstance(built, MPCPolicy)
    policy = RecordingPolicy(built)
    res = run_case(case, policy, config)
    step = np.subtract(case.target, case.start)
    band = settling_band(step)
    params = case.params()
    print(f"seed {args.seed} case {args.case}: payload {case.payload_class}, mount {case.mount}")
    print(f"step [rad] {_fmt(step, 3)}; band [mrad] {_fmt(band * 1e3, 1)}")
    print(f"plant Coulomb [N·m] {_fmt(np.asarray(params.coulomb_friction), 2)}; "
          f"viscous [N·m·s/rad] {_fmt(np.asarray(params.viscous_friction), 2)}")
    print(f"plant armature [kg·m²] {_fmt(np.asarray(params.armature), 4)}; no-load speed [rad/s] "
          f"{_fmt(params.omega_max, 2)}; dead-band [mA] {_fmt(np.asarray(params.current_deadband_ma), 0)}")
    hold, slope = holding_torque_and_slope(MujocoArm(params, case.payload), np.asarray(case.target, dtype=float))
    print(f"holding torque at the target [N·m] {_fmt(hold, 2)}; its slope dτ_j/dq_j [N·m/rad] {_fmt(slope, 3)}")
    settle = ["never" if s is None else f"{s:.2f}" for s in res.metrics.settling_time_s]
    print(f"settling [s] {' '.join(settle)}; overshoot [%] {_fmt(np.asarray(res.metrics.overshoot_pct), 1)}")
    cols = [JOINTS.index(args.joint)] if args.joint else list(range(len(JOINTS)))
    t = res.t - res.t[0]
    err = (np.asarray(case.target)[None, :] - res.q) / band[None, :]
    print("t [s]  (r−q)/band | q̇ [rad/s] | u [N·m] | d̂ [N·m] | ĝ | β̂ [N·m·s/rad]")
    for k in range(0, t.size, max(args.every, 1)):
        d, g, beta = policy.estimates[min(k, len(policy.estimates) - 1)]
        print(f"{t[k]:5.2f}  {_fmt(err[k, cols], 2)} | {_fmt(res.dq[k, cols], 3)} | {_fmt(res.u[k, cols], 2)} | "
              f"{_fmt(d[cols], 2)} | {_fmt(g[cols], 2)} | {_fmt(beta[cols], 3)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
