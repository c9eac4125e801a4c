"""The disturbance estimator's measurement noise V, measured: the model's one-step residual on the unloaded arm.

    nice -n 5 .venv/bin/python bench/disturbance_noise.py --runs 24 \
        --out bench/results/disturbance_noise.json

On the unloaded nominal plant the true input disturbance is zero up to what the model gets wrong, so the spread of
r_k = x_(k+1) − f(x_k, ũ_k) there is the noise the filter must average out (``MPCConfig.disturbance_noise_q`` /
``_dq``). Trajectories: random steps (the control benchmark's step rule: 0.2–0.8 rad per joint in either direction,
0.1 rad inside the limits; training seeds only) tracked by the NNMPC in the tier-2 loop with the ROS loop's timing
of the driver's ``command_sync: cycle`` (``delay_steps`` 1, so that one command acts over each whole period), both
mounts; ũ_k is the torque that acted over [t_k, t_(k+1)] (the command computed a period earlier). Prints per
joint the residual's σ (all samples, and samples with |q̇| < 0.05 rad/s), the lag-1 autocorrelation and the residual
expressed as a torque (least squares through B_k per sample), and writes them as JSON.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from reach_nnmpc.arm import CONTROLLED_JOINTS, joint_by_name
from reach_nnmpc.loop.closed_loop import MPCPolicy, mujoco_plant, run_closed_loop
from reach_nnmpc.model.modelfile import load_model, packaged_model_path
from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.controller import NNMPC

SPEED_BINS = (0.0, 0.05, 0.2, 0.5, 10.0)  # |q̇| [rad/s]


def random_step(rng: np.random.Generator) -> tuple[list[float], list[float]]:
    start, target = [], []
    for name in CONTROLLED_JOINTS:
        spec = joint_by_name(name)
        lo, hi = spec.position_min + 0.1, spec.position_max - 0.1
        step = float(rng.uniform(0.2, 0.8)) * (1.0 if rng.random() < 0.5 else -1.0)
        q0 = float(rng.uniform(lo + max(0.0, -step), hi - max(0.0, step)))
        start.append(q0)
        target.append(q0 + step)
    return start, target


def residuals(model: Any, config: MPCConfig, seed: int, duration: float) -> dict[str, np.ndarray]:
    rng = np.random.default_rng([seed, 7])
    start, target = random_step(rng)
    mount = "upright" if rng.random() < 0.5 else "inverted"
    plant = mujoco_plant(None, start, seed=seed, mount=mount)
    res = run_closed_loop(plant, MPCPolicy(NNMPC(model, config)), target, duration, latency="period")
    x = np.hstack([res.q, res.dq])
    acting = res.u[:-2]  # u row k acts over [t_(k+1), t_(k+2)]
    x_prev, x_next = x[1:-1], x[2:]
    pred, _, b = model.step_jacobian(x_prev, acting)
    r = x_next - pred
    torque = np.array([np.linalg.lstsq(bk, rk, rcond=None)[0] for bk, rk in zip(b, r, strict=True)])
    return {"r": r, "dq": x_prev[:, 4:], "torque": torque}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=24)
    ap.add_argument("--seed", type=int, default=1, help="first training seed (1-999)")
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    model = load_model(packaged_model_path()).fast
    # the cycle mode (command_sync: cycle): a whole period of delay, so each period pairs with one command
    config = MPCConfig(max_solve_ms=1000.0, delay_steps=1, delay_fraction=0.0)
    parts = []
    for i in range(args.runs):
        parts.append(residuals(model, config, args.seed + i, args.duration))
        print(f"run {i + 1}/{args.runs}", file=sys.stderr, flush=True)
    r = np.vstack([p["r"] for p in parts])
    dq = np.vstack([p["dq"] for p in parts])
    torque = np.vstack([p["torque"] for p in parts])
    n = len(CONTROLLED_JOINTS)
    still = np.abs(dq) < 0.05
    lag1 = [float(np.mean([np.corrcoef(p["r"][:-1, j], p["r"][1:, j])[0, 1] for p in parts])) for j in range(2 * n)]
    out = {
        "runs": args.runs, "samples": int(r.shape[0]), "seeds": [args.seed, args.seed + args.runs - 1],
        "sigma_q": r[:, :n].std(axis=0).tolist(), "sigma_dq": r[:, n:].std(axis=0).tolist(),
        "sigma_dq_still": [float(r[still[:, j], n + j].std()) for j in range(n)],
        "mean_q": r[:, :n].mean(axis=0).tolist(), "mean_dq": r[:, n:].mean(axis=0).tolist(),
        "lag1_autocorrelation": lag1,
        "speed_bins": list(SPEED_BINS),
        "sigma_dq_by_speed": [[float(r[(np.abs(dq[:, j]) >= lo) & (np.abs(dq[:, j]) < hi), n + j].std())
                               if np.any((np.abs(dq[:, j]) >= lo) & (np.abs(dq[:, j]) < hi)) else None
                               for lo, hi in itertools.pairwise(SPEED_BINS)] for j in range(n)],
        "sigma_q_by_speed": [[float(r[(np.abs(dq[:, j]) >= lo) & (np.abs(dq[:, j]) < hi), j].std())
                              if np.any((np.abs(dq[:, j]) >= lo) & (np.abs(dq[:, j]) < hi)) else None
                              for lo, hi in itertools.pairwise(SPEED_BINS)] for j in range(n)],
        "torque_sigma": torque.std(axis=0).tolist(), "torque_p95": np.percentile(np.abs(torque), 95, axis=0).tolist(),
    }
    print(json.dumps(out, indent=1))
    if args.out is not None:
        args.out.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
