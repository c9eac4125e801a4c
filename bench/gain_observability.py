"""Where the input-gain estimate ĝ goes on the unloaded nominal arm, whose true input gain is 1 (docs/tuning.md).

    MPLBACKEND=Agg .venv/bin/python bench/gain_observability.py

The default NNMPC (gain estimation on) in the cycle command mode (a whole period of delay) steps the unloaded arm
0.5 rad per joint (test_closed_loop's case) for 8 s, once on the nominal plant and once on the same plant without
Coulomb friction and current dead-band; prints ĝ at rest. Then the recorded run is replayed through the filter alone
with the acting command taken 0–3 periods back: the residual is smallest at the configured delay (1), so the command
alignment is right.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from reach_nnmpc.loop.closed_loop import MPCPolicy, run_closed_loop
from reach_nnmpc.model.modelfile import load_model
from reach_nnmpc.mpc.config import MPCConfig
from reach_nnmpc.mpc.controller import NNMPC
from reach_nnmpc.mpc.disturbance import DisturbanceEstimator
from reach_nnmpc.sim.mujoco_arm import MujocoArm
from reach_nnmpc.sim.params import ArmParams

START, TARGET = [1.2, 1.3, 1.1, 1.1], [1.7, 1.8, 1.6, 1.6]


def main() -> None:
    model = load_model(Path(__file__).resolve().parent.parent / "reach_nnmpc" / "data" / "default_model.npz").fast
    # the cycle mode (command_sync: cycle, delay_steps 1): the replay below shifts by whole periods
    config = MPCConfig(max_solve_ms=1000.0, delay_steps=1, delay_fraction=0.0)
    nominal = ArmParams.nominal()
    plants = {"nominal": nominal,
              "no Coulomb friction, no dead-band": dataclasses.replace(
                  nominal, coulomb_friction=(0.0,) * 4, current_deadband_ma=(0.0,) * 4)}
    for name, params in plants.items():
        ctl = NNMPC(model, config)
        gains: list[np.ndarray] = []
        sent: list[np.ndarray] = []
        finish = ctl.finish

        def recording(prepared, result, t_start=None, finish=finish, ctl=ctl, gains=gains, sent=sent):  # type: ignore[no-untyped-def]
            out = finish(prepared, result, t_start)
            gains.append(ctl.memory.disturbance_gain.copy())
            sent.append(out.u.copy())
            return out

        ctl.finish = recording  # type: ignore[method-assign]
        arm = MujocoArm(params, None, seed=0)
        arm.set_joint_positions(np.asarray(START))
        res = run_closed_loop(arm, MPCPolicy(ctl), TARGET, 8.0)
        g = np.asarray(gains)
        print(f"{name}: g during the move (0.5-2 s) min {np.round(g[10:40].min(0), 2)} max "
              f"{np.round(g[10:40].max(0), 2)}; at rest (3-8 s) min {np.round(g[60:].min(0), 2)} max "
              f"{np.round(g[60:].max(0), 2)} (E, D, C, B; clamp 0.3-3)")
        x = np.hstack([res.q, res.dq])
        u = np.asarray(sent)
        for lag in (0, 1, 2, 3):
            est = DisturbanceEstimator(model, config.disturbance_settings())
            d, gk, beta, cov = np.zeros(4), np.ones(4), np.zeros(4), est.initial_cov()
            residuals = []
            for k in range(4, len(u) - 1):
                step = est.update(d, gk, cov, x[k], u[k - lag], x[k + 1], None, u[k - lag] - u[k - lag - 1],
                                  damping=beta)
                d, gk, beta, cov = step.d, step.g, step.damping, step.cov
                residuals.append(step.residual[4:])
            rms = np.sqrt(np.mean(np.square(residuals), axis=0))
            print(f"  replay, acting command {lag} period(s) back: velocity residual rms {np.round(rms, 4)} rad/s")


if __name__ == "__main__":
    main()
