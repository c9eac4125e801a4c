"""Trajectory tracking in the tier-2 closed loop (MuJoCo arm, the shipped model, no ROS): NNMPC beside PID.

    MPLBACKEND=Agg nice -n 5 .venv/bin/python bench/bench_tracking.py --seeds 12 --out bench/results/tracking.json

Each seed draws a smooth random joint trajectory: minimum-jerk segments through 4 waypoints drawn 0.3 rad inside
the joint limits, each segment 1.5-3 s, a waypoint at most 0.5 rad per joint from the previous one (the arm's
velocity clamps allow ~0.5 rad/s). The arm starts at rest on the first waypoint, unloaded, nominal physics, the
sensor noise seeded by the seed; the ROS loop's timing for the configuration (by default the same-cycle command,
half a period after its state). Controllers:

- ``nnmpc``: the reference over the horizon is sampled from the trajectory (positions and velocities at the times
  of the predicted states), the way nnmpc_node follows ``~/joint_trajectory``;
- ``nnmpc_chase``: the same controller given only the trajectory's current point and velocity each period, held
  over the horizon (what a plain ``~/reference`` stream gives it);
- ``pid``: the baseline PID on the trajectory's current point, with the tuned gains and the unloaded-gravity
  feed-forward of ``reach_nnmpc/data/pid.yaml`` (``nodes/nnmpc_setup.pid_baseline``: what nnmpc_node's
  ``controller: pid`` runs).

Figures per run: RMSE of each joint against the trajectory over the whole run, and the tool point's RMSE (mm,
forward kinematics of the measured and the reference pose). The JSON holds every run; the plot shows the
distributions and one run's joints against their reference.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from reach_nnmpc.arm import CONTROLLED_JOINTS, joint_by_name
from reach_nnmpc.kinematics import tool_position
from reach_nnmpc.loop.closed_loop import StepInfo, mujoco_plant, run_closed_loop
from reach_nnmpc.model.modelfile import load_model, packaged_model_path
from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.controller import NNMPC
from reach_nnmpc.mpc.pid import JointPID
from reach_nnmpc.nodes.nnmpc_setup import pid_baseline
from reach_nnmpc.trajectory import JointTrajectoryReference, minimum_jerk

CONTROLLERS = ("nnmpc", "nnmpc_chase", "pid")
SPECS = [joint_by_name(j) for j in CONTROLLED_JOINTS]
LO = np.array([s.position_min for s in SPECS]) + 0.3
HI = np.array([s.position_max for s in SPECS]) - 0.3


def random_trajectory(seed: int, waypoints: int = 4) -> JointTrajectoryReference:
    rng = np.random.default_rng(10_000 + seed)
    points = [rng.uniform(LO, HI)]
    for _ in range(waypoints - 1):
        points.append(np.clip(points[-1] + rng.uniform(-0.5, 0.5, 4), LO, HI))
    durations = list(rng.uniform(1.5, 3.0, waypoints - 1))
    return minimum_jerk(np.asarray(points), durations, sample_dt=0.1)


class TrajectoryPolicy:
    """One of the ``CONTROLLERS`` following ``trajectory`` (the loop's constant reference is ignored): a policy for
    ``run_closed_loop``, which then times its commands as the ROS loop would for the configuration."""

    def __init__(self, kind: str, model: Any, trajectory: JointTrajectoryReference, config: MPCConfig,
                 dt: float) -> None:
        self.name = kind
        self.trajectory = trajectory
        self.config = config
        self.dt = dt
        # ``controller``: the attribute run_closed_loop reads for the timing (a PID runs in the default mode)
        self.controller = NNMPC(model, config) if kind.startswith("nnmpc") else None
        self.pid: JointPID | None = pid_baseline(config, "upright") if kind == "pid" else None
        self.started = False

    def reset(self) -> None:
        if self.controller is not None:
            self.controller.reset()
        if self.pid is not None:
            self.pid.reset()
        self.started = False

    def __call__(self, t: float, q: np.ndarray, dq: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, StepInfo]:
        r_now, v_now = self.trajectory.sample(t)
        wall = time.perf_counter()
        if self.controller is not None and self.name == "nnmpc":
            # one row per period from now: now, the delay steps, then the plan's N predicted states
            rows = 1 + self.config.delay_steps + self.config.horizon
            r_h, v_h = self.trajectory.sample(t + self.dt * np.arange(rows))
            u = self.controller.solve(q, dq, r_h, v_h, now=t, reference_changed=not self.started).u
        elif self.controller is not None:
            u = self.controller.solve(q, dq, r_now, v_now, now=t).u
        else:
            assert self.pid is not None
            u = self.pid.step(q, dq, r_now, self.dt)
        self.started = True
        return u, StepInfo(solve_ms=(time.perf_counter() - wall) * 1000.0)


def track(kind: str, model: Any, trajectory: JointTrajectoryReference, seed: int, dt: float = 0.05,
          tail_s: float = 1.0) -> dict[str, Any]:
    """One run: the trajectory, then ``tail_s`` holding its end, in ``run_closed_loop`` with the ROS loop's timing
    for the configuration (``closed_loop.loop_latency``: by default the command ``delay_fraction``·dt after its
    state, the driver's ``command_sync: immediate``)."""
    config = MPCConfig(max_solve_ms=500.0)  # the evaluation budget binds, not the wall clock: deterministic
    start, _ = trajectory.sample(0.0)
    end, _ = trajectory.sample(trajectory.end)
    steps = round((trajectory.end + tail_s) / dt)
    policy = TrajectoryPolicy(kind, model, trajectory, config, dt)
    res = run_closed_loop(mujoco_plant(None, list(start), seed=seed), policy, end, steps * dt, dt=dt)
    q_arr = res.q
    r_arr = np.asarray([trajectory.sample(float(t))[0] for t in res.t])
    tool_err = [np.linalg.norm(tool_position(a) - tool_position(b)) for a, b in zip(q_arr, r_arr, strict=True)]
    return {"controller": kind, "seed": seed, "duration_s": float(steps * dt),
            "rmse_rad": np.sqrt(np.mean((q_arr - r_arr) ** 2, axis=0)).tolist(),
            "tool_rmse_mm": float(np.sqrt(np.mean(np.square(tool_err))) * 1000.0),
            "tool_max_mm": float(np.max(tool_err) * 1000.0),
            "solve_ms_p50": float(np.median(res.solve_ms)), "q": q_arr.tolist(), "r": r_arr.tolist()}


def plot(runs: list[dict[str, Any]], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5))
    kinds = [k for k in CONTROLLERS if any(r["controller"] == k for r in runs)]
    data = [[r["tool_rmse_mm"] for r in runs if r["controller"] == k] for k in kinds]
    axes[0].boxplot(data, tick_labels=kinds)
    axes[0].set_ylabel("tool RMSE against the trajectory [mm]")
    axes[0].set_title(f"{len(data[0])} random minimum-jerk trajectories")
    seed = runs[0]["seed"]
    for kind, style in zip(kinds, ("-", "--", ":"), strict=False):
        run = next(r for r in runs if r["controller"] == kind and r["seed"] == seed)
        q = np.asarray(run["q"])
        axes[1].plot(np.arange(len(q)) * 0.05, q[:, 1], style, label=f"D, {kind}")
    r = np.asarray(runs[0]["r"])
    axes[1].plot(np.arange(len(r)) * 0.05, r[:, 1], "k", lw=0.8, label="D reference")
    axes[1].set_xlabel("t [s]")
    axes[1].set_ylabel("shoulder D [rad]")
    axes[1].set_title(f"seed {seed}")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=12)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    parser.add_argument("--out", type=Path, default=Path("bench/results/tracking.json"))
    args = parser.parse_args(argv)
    model = load_model(packaged_model_path()).fast
    runs = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        trajectory = random_trajectory(seed)
        for kind in args.controllers:
            run = track(kind, model, trajectory, seed)
            runs.append(run)
            print(f"[tracking] seed {seed} {kind:12s} tool RMSE {run['tool_rmse_mm']:6.2f} mm, joints RMSE "
                  f"{np.round(run['rmse_rad'], 4).tolist()} rad", file=sys.stderr, flush=True)
    summary = {}
    for kind in args.controllers:
        values = np.array([r["tool_rmse_mm"] for r in runs if r["controller"] == kind])
        joints = np.array([r["rmse_rad"] for r in runs if r["controller"] == kind])
        summary[kind] = {"runs": int(values.size), "tool_rmse_mm_median": float(np.median(values)),
                         "tool_rmse_mm_min": float(values.min()), "tool_rmse_mm_max": float(values.max()),
                         "joint_rmse_rad_median": np.median(joints, axis=0).tolist()}
        print(f"[tracking] {kind}: tool RMSE median {np.median(values):.2f} mm "
              f"(min {values.min():.2f}, max {values.max():.2f}, {values.size} runs)", file=sys.stderr)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    plot(runs, args.out.with_suffix(".png"))
    light = [{k: v for k, v in r.items() if k not in ("q", "r")} for r in runs]
    args.out.write_text(json.dumps({"summary": summary, "runs": light}, indent=1) + "\n")
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
