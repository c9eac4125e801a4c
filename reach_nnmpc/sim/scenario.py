"""What a simulated recording carries besides the plant: payload, mount and vehicle motion, drawn from a seed.

``resolve_scenario(payload, mount, base_motion, seed)`` turns the command-line choices of ``reach-nnmpc collect``
into a :class:`Scenario`:

- ``payload``: ``none``, ``wrench``, ``weights`` or a payload YAML as given; ``random-body``: a random rigid body
  (:func:`~reach_nnmpc.sim.payloads.random_payload`); ``random``: one of the four classes of
  :data:`~reach_nnmpc.sim.payloads.PAYLOAD_CLASSES`, equally likely, then that class's payload;
- ``mount``: ``upright``, ``inverted`` or ``random`` (equally likely);
- ``base_motion``: as :func:`~reach_nnmpc.sim.base_motion.parse_base_motion` (``none``, ``random``, ...).

The draws use their own stream (``default_rng([seed, SCENARIO_STREAM])``), so adding them leaves the plant and the
excitation drawn from the same seed unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from reach_nnmpc.sim.base_motion import BaseMotion, parse_base_motion
from reach_nnmpc.sim.params import Mount
from reach_nnmpc.sim.payloads import (
    BUILTIN_PAYLOADS,
    PAYLOAD_CLASSES,
    Payload,
    load_payload,
    payload_of_class,
    payload_to_dict,
)

SCENARIO_STREAM = 0x5CE7A7


@dataclass(frozen=True)
class Scenario:
    payload: Payload | None
    payload_class: str  # one of PAYLOAD_CLASSES, or "custom" for a YAML payload
    mount: Mount
    base_motion: BaseMotion | None

    def as_dict(self) -> dict[str, Any]:
        return {"payload_class": self.payload_class,
                "payload_spec": None if self.payload is None else payload_to_dict(self.payload),
                "mount": self.mount,
                "base_motion": None if self.base_motion is None else self.base_motion.as_dict()}


def resolve_scenario(payload: str, mount: str, base_motion: str, seed: int) -> Scenario:
    """See the module docstring; a bad choice raises ValueError with a one-line message."""
    rng = np.random.default_rng([seed, SCENARIO_STREAM])
    key = payload.strip().lower()
    if key == "random":
        payload_class = PAYLOAD_CLASSES[int(rng.integers(len(PAYLOAD_CLASSES)))]
        chosen = payload_of_class(payload_class, rng)
    elif key == "random-body":
        payload_class, chosen = "random", payload_of_class("random", rng)
    else:
        chosen = load_payload(payload)
        payload_class = key if key in BUILTIN_PAYLOADS else ("none" if chosen is None else "custom")
    if mount == "random":
        resolved: Mount = "upright" if rng.random() < 0.5 else "inverted"
    elif mount in ("upright", "inverted"):
        resolved = "upright" if mount == "upright" else "inverted"
    else:
        raise ValueError(f"mount must be upright, inverted or random, got {mount!r}")
    return Scenario(chosen, payload_class, resolved, parse_base_motion(base_motion, seed))
