"""Payloads gripped in the jaws, attached rigidly to the wrist body (link B) and unknown to the controller.

A payload is given in the **TCP frame**: origin at the DH end point (180 mm down the forearm, docs/physics.md §1.2),
z out of the jaws along the forearm, x across the jaws (the wrist link's x), y = z × x. The COM offset and the inertia
tensor (physical signs, about the COM) are expressed there. Buoyancy acts at the COM (a uniform object); drag is
quadratic on the COM's velocity, ½ρ·Cd·A·|v|·v; added mass is lumped isotropically (see mjcf.py).

Built-ins (docs/physics.md §5.2; the YAML files cite each number): ``wrench`` (0.5 kg 12" steel wrench, held across
the jaws so it loads the wrist) and ``weights`` (1 kg bundle of steel weights, 3×3×2 inches, loads the shoulder).
``load_payload(path.yaml)`` reads a custom one with the same keys. :func:`random_payload` draws a random rigid body
(the control benchmark's "random" class, §5.2): 0.1–1.5 kg dry, density log-uniform from flotation foam to lead, a
box of random aspect ratio and orientation with its COM anywhere within 0.12 m of the TCP.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

Vec3 = tuple[float, float, float]
Inertia6 = tuple[float, float, float, float, float, float]

BUILTIN_PAYLOADS: tuple[str, ...] = ("none", "wrench", "weights")
PAYLOAD_CLASSES: tuple[str, ...] = ("none", "wrench", "weights", "random")
"""The payload classes of the control benchmark and of the training data: none, the seed paper's two objects, and
random rigid bodies (:func:`random_payload`)."""
RANDOM_MASS = (0.1, 1.5)  # kg dry (the benchmark's range; the arm lifts 2 kg, §5.2)
RANDOM_DENSITY = (300.0, 11340.0)  # kg/m³, flotation foam (assumed) to lead, drawn log-uniformly
RANDOM_COM_RADIUS = 0.12  # m, COM within this distance of the TCP, any direction
RANDOM_ASPECT = 2.0  # each box side within ×/÷ this of the cube's
RANDOM_DRAG_COEFFICIENT = 1.05  # a blunt body, as the weights' face (§5.2)
RANDOM_ADDED_MASS_COEFFICIENT = 0.5  # Ca of a sphere, on the body's volume


@dataclass(frozen=True, slots=True)
class Payload:
    """A rigid object held in the jaws (SI units; TCP frame, see the module docstring)."""

    name: str
    mass: float  # kg, dry
    volume: float = 0.0  # m³ displaced (buoyancy ρ·V·g at the COM)
    com_offset: Vec3 = (0.0, 0.0, 0.0)  # m, COM w.r.t. the TCP, TCP frame
    inertia: Inertia6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # kg·m² about the COM: xx, yy, zz, xy, xz, yz (tensor)
    drag_coefficient: float = 0.0  # Cd on drag_area
    drag_area: float = 0.0  # m², projected area
    added_mass: float = 0.0  # kg, lumped isotropic
    description: str = ""

    def __post_init__(self) -> None:
        numbers = (self.mass, self.volume, *self.com_offset, *self.inertia, self.drag_coefficient, self.drag_area,
                   self.added_mass)
        if not all(math.isfinite(v) for v in numbers):
            raise ValueError(f"payload {self.name!r}: non-finite value")
        if self.mass <= 0 or self.volume < 0 or self.added_mass < 0 or self.drag_area < 0 or self.drag_coefficient < 0:
            raise ValueError(f"payload {self.name!r}: mass must be > 0 and volume, drag, added mass >= 0")

    def net_weight(self, water_density: float = 1000.0, gravity: float = 9.81) -> float:
        """Apparent weight in water [N] (positive = sinks)."""
        return (self.mass - water_density * self.volume) * gravity

    def drag_factor(self, water_density: float = 1000.0) -> float:
        """c in F = −c·|v|·v [N·s²/m²]: ½ρ·Cd·A."""
        return 0.5 * water_density * self.drag_coefficient * self.drag_area


def _vec3(value: Any, key: str) -> Vec3:
    items = [float(v) for v in value]
    if len(items) != 3:
        raise ValueError(f"payload {key}: expected 3 numbers, got {value!r}")
    return (items[0], items[1], items[2])


def _inertia6(value: Any) -> Inertia6:
    items = [float(v) for v in value]
    if len(items) == 3:
        items += [0.0, 0.0, 0.0]
    if len(items) != 6:
        raise ValueError(f"payload inertia: expected 3 or 6 numbers, got {value!r}")
    return (items[0], items[1], items[2], items[3], items[4], items[5])


_KEYS = {"name", "description", "mass", "volume", "com_offset", "inertia", "drag_coefficient", "drag_area",
         "added_mass"}


def payload_from_dict(data: dict[str, Any], default_name: str = "custom") -> Payload:
    """A :class:`Payload` from a mapping with the YAML keys (unknown keys are an error: typos must not pass)."""
    unknown = set(data) - _KEYS
    if unknown:
        raise ValueError(f"payload: unknown keys {sorted(unknown)}; known: {sorted(_KEYS)}")
    if "mass" not in data:
        raise ValueError("payload: 'mass' is required")
    return Payload(
        name=str(data.get("name", default_name)),
        mass=float(data["mass"]),
        volume=float(data.get("volume", 0.0)),
        com_offset=_vec3(data.get("com_offset", (0.0, 0.0, 0.0)), "com_offset"),
        inertia=_inertia6(data.get("inertia", (0.0, 0.0, 0.0))),
        drag_coefficient=float(data.get("drag_coefficient", 0.0)),
        drag_area=float(data.get("drag_area", 0.0)),
        added_mass=float(data.get("added_mass", 0.0)),
        description=str(data.get("description", "")).strip(),
    )


def load_payload(name_or_path: str | Path | None) -> Payload | None:
    """``"none"`` (or None/"") → None; ``"wrench"`` / ``"weights"`` → the built-ins; otherwise a YAML file path."""
    if name_or_path is None:
        return None
    key = str(name_or_path).strip()
    if key.lower() in ("", "none"):
        return None
    if key.lower() in BUILTIN_PAYLOADS:
        text = resources.files("reach_nnmpc.sim").joinpath("payloads", f"{key.lower()}.yaml").read_text("utf-8")
        default_name = key.lower()
    else:
        path = Path(key)
        if not path.is_file():
            raise ValueError(f"unknown payload {key!r}: not one of {BUILTIN_PAYLOADS} and no such file")
        text = path.read_text("utf-8")
        default_name = path.stem
    data = yaml.safe_load(text)
    if not isinstance(data, dict):
        raise ValueError(f"payload {key!r}: the YAML must be a mapping")
    return payload_from_dict(data, default_name)


def random_payload(rng: np.random.Generator, name: str = "random") -> Payload:
    """A random rigid body (see the module docstring), drawn from ``rng`` (advanced): uniform dry mass, log-uniform
    density, a box whose sides are each within ×/÷``RANDOM_ASPECT`` of a cube's, turned by a uniformly random
    rotation, with its COM uniform in the ball of radius ``RANDOM_COM_RADIUS`` about the TCP. Drag on the box's mean
    projected area (a quarter of its surface), added mass Ca = 0.5 of its volume in fresh water."""
    mass = float(rng.uniform(*RANDOM_MASS))
    density = math.exp(float(rng.uniform(math.log(RANDOM_DENSITY[0]), math.log(RANDOM_DENSITY[1]))))
    volume = mass / density
    ratios = np.exp(rng.uniform(-math.log(RANDOM_ASPECT), math.log(RANDOM_ASPECT), 3))
    sides = ratios * (volume / float(np.prod(ratios))) ** (1.0 / 3.0)
    a, b, c = (float(v) for v in sides)
    box = np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * mass / 12.0
    quat = rng.standard_normal(4)
    w, x, y, z = quat / np.linalg.norm(quat)
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                    [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                    [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    tensor = rot @ box @ rot.T
    direction = rng.standard_normal(3)
    direction /= np.linalg.norm(direction)
    com = direction * RANDOM_COM_RADIUS * float(rng.uniform(0.0, 1.0)) ** (1.0 / 3.0)
    area = (a * b + b * c + a * c) / 2.0  # mean projected area of a convex body = surface / 4
    return Payload(
        name=name, mass=mass, volume=volume, com_offset=(float(com[0]), float(com[1]), float(com[2])),
        inertia=(float(tensor[0, 0]), float(tensor[1, 1]), float(tensor[2, 2]), float(tensor[0, 1]),
                 float(tensor[0, 2]), float(tensor[1, 2])),
        drag_coefficient=RANDOM_DRAG_COEFFICIENT, drag_area=area,
        added_mass=RANDOM_ADDED_MASS_COEFFICIENT * 1000.0 * volume,
        description=f"random body {mass:.2f} kg dry, {density:.0f} kg/m³, "
                    f"{a * 100:.1f}×{b * 100:.1f}×{c * 100:.1f} cm, COM {np.linalg.norm(com) * 100:.1f} cm off the TCP")


def payload_to_dict(payload: Payload) -> dict[str, Any]:
    """The YAML keys of a payload (``payload_from_dict`` reads them back)."""
    return {"name": payload.name, "description": payload.description, "mass": payload.mass,
            "volume": payload.volume, "com_offset": list(payload.com_offset), "inertia": list(payload.inertia),
            "drag_coefficient": payload.drag_coefficient, "drag_area": payload.drag_area,
            "added_mass": payload.added_mass}


def payload_of_class(payload_class: str, rng: np.random.Generator) -> Payload | None:
    """A payload of one of :data:`PAYLOAD_CLASSES` (``rng`` is used, and advanced, only by the random class)."""
    if payload_class not in PAYLOAD_CLASSES:
        raise ValueError(f"unknown payload class {payload_class!r}; known: {PAYLOAD_CLASSES}")
    return random_payload(rng) if payload_class == "random" else load_payload(payload_class)
