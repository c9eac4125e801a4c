"""The control benchmark's cases: drawn reproducibly from a seed, infeasible draws rejected and counted.

Case ``index`` of seed ``S`` is drawn from ``numpy.random.default_rng([S, index, attempt])``, so a case does not
depend on how many cases are drawn, on their order or on the number of workers. Its payload class is
``PAYLOAD_CLASSES[index % 4]`` (balanced classes); everything else is random:

- payload: none, the seed paper's wrench or weights, or a random rigid body (``sim/payloads.random_payload``:
  0.1–1.5 kg dry, foam to lead, COM within 0.12 m of the TCP in any direction);
- plant: ``ArmParams.randomised`` (a drawn seed) with probability 3/4, else the nominal plant;
- mount: upright or inverted (base roll π), equally likely;
- start and target: per joint a step of 0.2–0.8 rad in either direction, both inside the joint limits shrunk by
  ``LIMIT_MARGIN``;
- with ``base_motion``: a ``BaseMotion.random`` (roll/pitch up to ±10°, heave up to ±0.1 m, 0.1–0.5 Hz).

**Feasibility** (a rejected draw is counted by reason and the next attempt drawn): the payload's net weight in
water must stay within the arm's 2 kg lift in either direction, and at start and target the static torque
g(q) − b(q) of the drawn plant, payload and mount (with a moving base: also at the four tilt corners with the
largest heave acceleration) must stay within ``TORQUE_FRACTION`` = 70 % of what the controller's torque bound
really delivers on that plant: the bound in nominal N·m is converted to mA by the driver's nominal map (clamped at
the driver's current limit); the plant's own torque per amp, dead-band and saturation decide what arrives
(docs/physics.md §2.3).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from reach_nnmpc.arm import CONTROLLED_JOINTS, joint_by_name
from reach_nnmpc.sim import statics
from reach_nnmpc.sim.base_motion import BaseMotion
from reach_nnmpc.sim.params import ArmParams, Mount
from reach_nnmpc.sim.payloads import PAYLOAD_CLASSES, Payload, payload_of_class, payload_to_dict

FloatArray = npt.NDArray[np.float64]

STEP_RANGE = (0.2, 0.8)  # rad per joint, either direction
LIMIT_MARGIN = 0.1  # rad: start and target stay this far inside every joint limit
NOMINAL_PLANT_SHARE = 0.25
TORQUE_FRACTION = 0.70
LIFT_LIMIT_KG = 2.0  # the arm's lift capacity underwater (the seed paper)
MAX_ATTEMPTS = 500

TRAINING_SEEDS = range(1, 1000)
"""Seeds for tuning (``bench/``): never used for reported figures."""
VALIDATION_SEEDS = range(1000, 2000)
"""Seeds for reported figures: never used for tuning."""


def split_of(seed: int) -> str:
    """``"training"``, ``"validation"`` or ``"other"`` (docs/benchmarks.md)."""
    if seed in TRAINING_SEEDS:
        return "training"
    if seed in VALIDATION_SEEDS:
        return "validation"
    return "other"


@dataclass(frozen=True)
class BenchCase:
    """One drawn, feasible case."""

    seed: int
    index: int
    attempt: int  # draws rejected before this one for this index
    payload_class: str
    payload: Payload | None
    plant_seed: int | None  # None: the nominal plant
    mount: Mount
    noise_seed: int
    start: tuple[float, ...]
    target: tuple[float, ...]
    base_motion: BaseMotion | None = None
    static_torque: dict[str, list[float]] = field(default_factory=dict)

    def params(self) -> ArmParams:
        if self.plant_seed is None:
            return ArmParams.nominal(self.mount)
        return ArmParams.randomised(self.plant_seed, mount=self.mount)

    def as_dict(self) -> dict[str, Any]:
        return {
            "seed": self.seed, "index": self.index, "attempt": self.attempt, "payload_class": self.payload_class,
            "payload": None if self.payload is None else payload_to_dict(self.payload),
            "plant": "nominal" if self.plant_seed is None else f"randomised({self.plant_seed})",
            "mount": self.mount, "noise_seed": self.noise_seed, "start": list(self.start),
            "target": list(self.target),
            "base_motion": None if self.base_motion is None else self.base_motion.as_dict(),
            "static_torque": self.static_torque,
        }


@dataclass
class DrawStats:
    """How many draws were rejected, by reason and by payload class."""

    rejected: dict[str, int] = field(default_factory=lambda: {"lift": 0, "static_torque": 0})
    rejected_by_class: dict[str, int] = field(default_factory=lambda: dict.fromkeys(PAYLOAD_CLASSES, 0))

    def add(self, reason: str, payload_class: str) -> None:
        self.rejected[reason] += 1
        self.rejected_by_class[payload_class] += 1

    def merge(self, other: DrawStats) -> None:
        for key, value in other.rejected.items():
            self.rejected[key] += value
        for key, value in other.rejected_by_class.items():
            self.rejected_by_class[key] += value

    @property
    def total(self) -> int:
        return sum(self.rejected.values())


def delivered_torque(params: ArmParams, u_min: Sequence[float], u_max: Sequence[float],
                     ) -> tuple[FloatArray, FloatArray]:
    """What the controller's bound really delivers on this plant [N·m], (towards +, towards −), both ≥ 0."""
    specs = [joint_by_name(name) for name in CONTROLLED_JOINTS]
    out = []
    for bound in (u_max, u_min):
        current = np.abs([s.torque_to_current_ma(float(b)) for s, b in zip(specs, bound, strict=True)])
        effective = np.maximum(current - np.asarray(params.current_deadband_ma), 0.0)
        torque = np.asarray(params.torque_per_amp) * effective / 1000.0
        out.append(np.minimum(torque, np.asarray(params.torque_limit)))
    return out[0], out[1]


def _gravities(params: ArmParams, motion: BaseMotion | None) -> list[FloatArray | None]:
    """Gravity vectors the static check covers: the fixed base, and with motion the tilt corners at the largest
    heave acceleration (a conservative bound on what the arm must hold)."""
    if motion is None or motion.is_still:
        return [None]
    heave = motion.heave
    g = params.gravity + abs(heave.amplitude) * (2 * math.pi * heave.frequency) ** 2
    out: list[FloatArray | None] = [None]
    for roll in (-abs(motion.roll.amplitude), abs(motion.roll.amplitude)):
        for pitch in (-abs(motion.pitch.amplitude), abs(motion.pitch.amplitude)):
            ct = math.cos(pitch)
            out.append(np.array([g * math.sin(pitch), -g * math.sin(roll) * ct, -g * math.cos(roll) * ct]))
    return out


def static_check(params: ArmParams, payload: Payload | None, poses: Sequence[Sequence[float]],
                 u_min: Sequence[float], u_max: Sequence[float], motion: BaseMotion | None = None,
                 fraction: float = TORQUE_FRACTION) -> tuple[bool, dict[str, list[float]]]:
    """(feasible, figures): every |g(q) − b(q)| at the poses within ``fraction`` of the delivered bound in its
    direction. The figures hold the worst static torque per joint and the delivered bound."""
    up, down = delivered_torque(params, u_min, u_max)
    worst_pos = np.zeros(4)
    worst_neg = np.zeros(4)
    for q in poses:
        for gravity in _gravities(params, motion):
            tau = statics.holding_torque(q, params, payload, gravity=gravity)
            worst_pos = np.maximum(worst_pos, tau)
            worst_neg = np.maximum(worst_neg, -tau)
    ok = bool(np.all(worst_pos <= fraction * up) and np.all(worst_neg <= fraction * down))
    figures = {"worst_static_pos": worst_pos.tolist(), "worst_static_neg": worst_neg.tolist(),
               "delivered_pos": up.tolist(), "delivered_neg": down.tolist()}
    return ok, figures


def net_mass(payload: Payload | None, params: ArmParams) -> float:
    """The payload's net mass in the plant's water [kg] (negative: it floats); the lift limit applies to |net|."""
    return 0.0 if payload is None else payload.mass - params.water_density * payload.volume


def _steps(rng: np.random.Generator, params: ArmParams) -> tuple[tuple[float, ...], tuple[float, ...]]:
    start, target = [], []
    for lo, hi in zip(params.position_min, params.position_max, strict=True):
        lo, hi = lo + LIMIT_MARGIN, hi - LIMIT_MARGIN
        step = float(rng.uniform(*STEP_RANGE)) * (1.0 if rng.random() < 0.5 else -1.0)
        q0 = float(rng.uniform(lo + max(0.0, -step), hi - max(0.0, step)))
        start.append(q0)
        target.append(q0 + step)
    return tuple(start), tuple(target)


def draw_case(seed: int, index: int, u_min: Sequence[float], u_max: Sequence[float], base_motion: bool = False,
              stats: DrawStats | None = None) -> BenchCase:
    """Case ``index`` of ``seed`` (see the module docstring); rejected attempts are counted into ``stats``."""
    payload_class = PAYLOAD_CLASSES[index % len(PAYLOAD_CLASSES)]
    for attempt in range(MAX_ATTEMPTS):
        rng = np.random.default_rng([seed, index, attempt])
        plant_seed = None if rng.random() < NOMINAL_PLANT_SHARE else int(rng.integers(1, 2**31 - 1))
        mount: Mount = "upright" if rng.random() < 0.5 else "inverted"
        noise_seed = int(rng.integers(0, 2**31 - 1))
        payload = payload_of_class(payload_class, rng)
        start, target = _steps(rng, ArmParams.nominal())
        motion = BaseMotion.random(rng) if base_motion else None
        params = ArmParams.nominal(mount) if plant_seed is None else ArmParams.randomised(plant_seed, mount=mount)
        net_kg = net_mass(payload, params)
        if abs(net_kg) > LIFT_LIMIT_KG:
            if stats is not None:
                stats.add("lift", payload_class)
            continue
        ok, figures = static_check(params, payload, (start, target), u_min, u_max, motion)
        if not ok:
            if stats is not None:
                stats.add("static_torque", payload_class)
            continue
        figures["net_payload_kg"] = [net_kg]
        return BenchCase(seed, index, attempt, payload_class, payload, plant_seed, mount, noise_seed, start, target,
                         motion, figures)
    raise RuntimeError(f"case {index} of seed {seed}: no feasible draw in {MAX_ATTEMPTS} attempts")


def draw_cases(seed: int, count: int, u_min: Sequence[float], u_max: Sequence[float], base_motion: bool = False,
               ) -> tuple[list[BenchCase], DrawStats]:
    """Cases 0 … count−1 of ``seed`` and the rejection counts."""
    stats = DrawStats()
    cases = [draw_case(seed, k, u_min, u_max, base_motion, stats) for k in range(count)]
    return cases, stats
