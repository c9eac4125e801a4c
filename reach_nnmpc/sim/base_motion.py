"""Motion of the vehicle under the arm: roll and pitch oscillation and heave (docs/physics.md §6.2).

The seed paper's runs were on a vehicle in the water, which rolls, pitches and heaves. For the arm that turns and
scales the apparent gravity in the vehicle frame, g_v(t) = Rᵀ(t)·(g_e − a(t)), with R the vehicle's attitude (ZYX,
yaw 0: R = Ry(pitch)·Rx(roll)) and a = (0, 0, z̈) its heave acceleration. The simulator (MuJoCo's world frame is the
vehicle frame) writes g_v into ``opt.gravity`` before each physics step; buoyancy is MuJoCo gravity compensation
above 1 (``sim/mjcf.py``), so it turns and scales with it, and so does the payload's (docs/physics.md §3.1). That is
the vehicle riding the wave orbit with the water around it: weight and buoyancy both follow g − a. The vehicle's
angular rate and acceleration (Euler and centripetal forces, at most ~6 % of g at the TCP for ±10° at 0.5 Hz) are
neglected.

A :class:`BaseMotion` is a plain description (three :class:`Oscillation` s); ``BaseMotion.random(seed)`` draws one
reproducibly (roll and pitch up to ±10° at 0.1–0.5 Hz, heave up to ±0.1 m at 0.1–0.5 Hz, random phases), and
:func:`parse_base_motion` reads the command-line form.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

MAX_TILT = math.radians(10.0)
"""[rad] largest roll or pitch amplitude drawn by :meth:`BaseMotion.random`."""
FREQUENCY_RANGE = (0.1, 0.5)
"""[Hz] frequencies drawn by :meth:`BaseMotion.random`."""
MAX_HEAVE = 0.1
"""[m] largest heave amplitude drawn (assumed: swell a few metres down; at 0.5 Hz, 1 m/s², a tenth of g)."""


@dataclass(frozen=True, slots=True)
class Oscillation:
    """x(t) = amplitude · sin(2π·frequency·t + phase); frequency 0 gives the constant amplitude·sin(phase)."""

    amplitude: float = 0.0
    frequency: float = 0.0  # Hz
    phase: float = 0.0  # rad

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.amplitude, self.frequency, self.phase)):
            raise ValueError(f"oscillation values must be finite, got {self}")
        if self.frequency < 0:
            raise ValueError(f"oscillation frequency must be >= 0 Hz, got {self.frequency}")

    @property
    def is_still(self) -> bool:
        return self.amplitude == 0.0 or (self.frequency == 0.0 and math.sin(self.phase) == 0.0)

    def value(self, t: float) -> float:
        return self.amplitude * math.sin(2.0 * math.pi * self.frequency * t + self.phase)

    def acceleration(self, t: float) -> float:
        w = 2.0 * math.pi * self.frequency
        return -self.amplitude * w * w * math.sin(w * t + self.phase)


@dataclass(frozen=True, slots=True)
class BaseMotion:
    """Vehicle roll and pitch [rad] and heave [m, up] over time."""

    roll: Oscillation = field(default_factory=Oscillation)
    pitch: Oscillation = field(default_factory=Oscillation)
    heave: Oscillation = field(default_factory=Oscillation)

    def __post_init__(self) -> None:
        for name in ("roll", "pitch"):
            if abs(getattr(self, name).amplitude) > math.pi / 2:
                raise ValueError(f"{name} amplitude must be within ±90°, got {getattr(self, name).amplitude} rad")

    @property
    def is_still(self) -> bool:
        """True when nothing moves: the plant is then exactly the fixed-base plant (gravity is never touched)."""
        return self.roll.is_still and self.pitch.is_still and self.heave.is_still

    def gravity(self, t: float, g: float = 9.81) -> np.ndarray:
        """The apparent gravity in the vehicle frame at time ``t`` [m/s²], (0, 0, −g) when still."""
        return np.array(self.gravity_tuple(t, g))

    def gravity_tuple(self, t: float, g: float = 9.81) -> tuple[float, float, float]:
        """:meth:`gravity` as a tuple (cheap enough for every physics step)."""
        phi, theta = self.roll.value(t), self.pitch.value(t)
        magnitude = g + self.heave.acceleration(t)  # z up: accelerating upwards adds to the weight
        ct = math.cos(theta)
        # Rᵀ·(0, 0, −G) with R = Ry(θ)·Rx(φ): −G times R's third row (−sin θ, sin φ cos θ, cos φ cos θ)
        return (magnitude * math.sin(theta), -magnitude * math.sin(phi) * ct, -magnitude * math.cos(phi) * ct)

    @classmethod
    def random(cls, seed: int | np.random.Generator, max_tilt: float = MAX_TILT,
               frequency: tuple[float, float] = FREQUENCY_RANGE, max_heave: float = MAX_HEAVE) -> BaseMotion:
        """Roll, pitch and heave with amplitudes uniform in [0, max], frequencies uniform in ``frequency``, phases
        uniform in [0, 2π), reproducibly from ``seed`` (an int or a numpy Generator that is advanced)."""
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)

        def draw(amplitude: float) -> Oscillation:
            return Oscillation(float(rng.uniform(0.0, amplitude)), float(rng.uniform(*frequency)),
                               float(rng.uniform(0.0, 2.0 * math.pi)))

        return cls(draw(max_tilt), draw(max_tilt), draw(max_heave))

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BaseMotion:
        return cls(*(Oscillation(**data.get(name, {})) for name in ("roll", "pitch", "heave")))

    def describe(self) -> str:
        if self.is_still:
            return "fixed base"
        parts = []
        for name, osc, unit, scale in (("roll", self.roll, "°", 180.0 / math.pi),
                                       ("pitch", self.pitch, "°", 180.0 / math.pi),
                                       ("heave", self.heave, " m", 1.0)):
            if not osc.is_still:
                parts.append(f"{name} ±{abs(osc.amplitude) * scale:.3g}{unit} at {osc.frequency:.3g} Hz")
        return ", ".join(parts)


def parse_base_motion(text: str | None, seed: int = 0) -> BaseMotion | None:
    """The command-line form: ``none`` (or empty) → None; ``random`` → :meth:`BaseMotion.random` (``seed``);
    ``random:N`` → drawn from seed N; ``roll=DEG@HZ,pitch=DEG@HZ,heave=M@HZ`` (any subset, phase 0) → that motion.
    Anything else raises ValueError with a one-line message."""
    spec = (text or "").strip().lower()
    if spec in ("", "none", "off"):
        return None
    if spec == "random":
        return BaseMotion.random(seed)
    if spec.startswith("random:"):
        try:
            return BaseMotion.random(int(spec.split(":", 1)[1]))
        except ValueError:
            raise ValueError(f"base motion {text!r}: 'random:N' needs an integer seed") from None
    parts: dict[str, Oscillation] = {}
    for item in spec.split(","):
        name, _, value = item.partition("=")
        name = name.strip()
        amplitude, at, frequency = value.partition("@")
        if name not in ("roll", "pitch", "heave") or not at or name in parts:
            raise ValueError(f"base motion {text!r}: expected none, random, random:N or "
                             "roll=DEG@HZ,pitch=DEG@HZ,heave=M@HZ")
        try:
            amp, freq = float(amplitude), float(frequency)
        except ValueError:
            raise ValueError(f"base motion {text!r}: {item!r} is not NAME=AMPLITUDE@HZ") from None
        if not (math.isfinite(amp) and math.isfinite(freq) and freq >= 0):
            raise ValueError(f"base motion {text!r}: {item!r} needs a finite amplitude and a frequency >= 0")
        parts[name] = Oscillation(math.radians(amp) if name != "heave" else amp, freq)
    return BaseMotion(**parts)
