"""How low a benchmark case's IAE can go: every joint racing at the torque bound (docs/benchmarks.md §Rounds 12–19).

The case's own plant (payload, mount, randomised physics, base motion) starts at rest at the case's start and every
joint is driven at the torque bound (in the firmware's nominal N·m per amp, as the controllers' bounds are) towards
its target, with nothing held back for braking. A joint's error counts until it first reaches its target and is
zero after, as if it could stop dead there. Optimistic twice over (no deceleration, no settling), so no controller
with the same bound reaches this IAE; an estimate of a floor rather than a strict one (under another policy one
joint's motion can help another's through the coupling).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from reach_nnmpc.arm import CONTROLLED_JOINTS, joint_by_name
from reach_nnmpc.loop.bench_cases import BenchCase
from reach_nnmpc.loop.benchmark import DURATION_S, case_plant
from reach_nnmpc.loop.closed_loop import apply_torque

STEP_S = 0.001
"""s between the race's current updates and error samples (the physics runs finer)."""


def race_iae(case: BenchCase, u_bound: Sequence[float], duration: float = DURATION_S) -> float:
    """Σ_j ∫ |e_j| dt [rad·s] until joint j first reaches its target, every joint at ``u_bound`` [N·m] towards it."""
    arm = case_plant(case)
    specs = [joint_by_name(name) for name in CONTROLLED_JOINTS]
    target = np.asarray(case.target, dtype=float)
    direction = np.sign(target - np.asarray(case.start, dtype=float))
    push = direction * np.abs(np.asarray(u_bound, dtype=float))
    racing = direction != 0.0
    apply_torque(arm, specs, push)  # as the driver sends a torque: the nominal N·m per amp, the current clamp
    iae = 0.0
    for _ in range(round(duration / STEP_S)):
        err = (target - arm.joint_positions()) * direction
        arrived = racing & (err <= 0.0)
        racing &= ~arrived
        if arrived.any():  # stop pushing the arrived, so that they do not drag the others with them
            apply_torque(arm, specs, np.where(racing, push, 0.0))
        if not racing.any():
            break
        iae += float(err[racing].sum()) * STEP_S
        arm.advance(STEP_S)
    return iae
