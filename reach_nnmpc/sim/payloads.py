"""Payloads gripped in the jaws, attached rigidly to the wrist body (link B) and unknown to the controller.

A payload is given in the **TCP frame**: origin at the DH end point (180 mm down the forearm, ref §1.2), z out of the
jaws along the forearm, x across the jaws (the wrist link's x), y = z × x. The COM offset and the inertia tensor
(physical signs, about the COM) are expressed there. Buoyancy acts at the COM (a uniform object); drag is quadratic
on the COM's velocity, ½ρ·Cd·A·|v|·v; added mass is lumped isotropically (see mjcf.py).

Built-ins (``../shared/reference/reach-alpha5-physics.md`` §5.2; the YAML files cite each number): ``wrench``
(0.5 kg 12" steel wrench, held across the jaws so it loads the wrist) and ``weights`` (1 kg bundle of steel weights,
3×3×2 inches, loads the shoulder). ``load_payload(path.yaml)`` reads a custom one with the same keys.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

Vec3 = tuple[float, float, float]
Inertia6 = tuple[float, float, float, float, float, float]

BUILTIN_PAYLOADS: tuple[str, ...] = ("none", "wrench", "weights")
# The Alpha 5's rated payload, "2 kg at full reach" (a vendor spec summary; docs/physics.md): the simulator refuses
# heavier ones rather than simulate an arm lifting what the real one cannot.
MAX_PAYLOAD_KG = 2.0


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
        if self.mass > MAX_PAYLOAD_KG:
            raise ValueError(f"payload {self.name!r}: {self.mass:g} kg is beyond the arm's {MAX_PAYLOAD_KG:g} kg lift")

    def net_weight(self, water_density: float = 1000.0, gravity: float = 9.81) -> float:
        """Apparent weight in water [N] (positive = sinks)."""
        return (self.mass - water_density * self.volume) * gravity

    def drag_factor(self, water_density: float = 1000.0) -> float:
        """c in F = −c·|v|·v [N·s²/m²]: ½ρ·Cd·A."""
        return 0.5 * water_density * self.drag_coefficient * self.drag_area


def _numbers(value: Any, key: str) -> list[float]:
    if isinstance(value, str | bytes) or not hasattr(value, "__iter__"):
        raise ValueError(f"payload {key}: expected a list of numbers, got {value!r}")
    try:
        return [float(v) for v in value]
    except (TypeError, ValueError):
        raise ValueError(f"payload {key}: expected numbers, got {value!r}") from None


def _number(data: dict[str, Any], key: str, default: float) -> float:
    value = data.get(key, default)
    if isinstance(value, bool):
        raise ValueError(f"payload {key}: expected a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"payload {key}: expected a number, got {value!r}") from None


def _vec3(value: Any, key: str) -> Vec3:
    items = _numbers(value, key)
    if len(items) != 3:
        raise ValueError(f"payload {key}: expected 3 numbers, got {value!r}")
    return (items[0], items[1], items[2])


def _inertia6(value: Any) -> Inertia6:
    items = _numbers(value, "inertia")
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
        mass=_number(data, "mass", 0.0),
        volume=_number(data, "volume", 0.0),
        com_offset=_vec3(data.get("com_offset", (0.0, 0.0, 0.0)), "com_offset"),
        inertia=_inertia6(data.get("inertia", (0.0, 0.0, 0.0))),
        drag_coefficient=_number(data, "drag_coefficient", 0.0),
        drag_area=_number(data, "drag_area", 0.0),
        added_mass=_number(data, "added_mass", 0.0),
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
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:  # one line: where it broke
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        raise ValueError(f"payload {key!r}: not valid YAML{where}: {getattr(exc, 'problem', None) or exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"payload {key!r}: the YAML must be a mapping")
    try:
        return payload_from_dict(data, default_name)
    except ValueError as exc:
        raise ValueError(f"{key}: {exc}") from None
