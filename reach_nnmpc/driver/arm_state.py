"""What one poll of the arm returns: :class:`ArmState`, the joint state in SI units with its freshness and age.

Separate from the client so that what consumes states (the driver loop, the driver node, the replay checks) reads
the record without the machinery that gathers it (reply matching, dispatch, the link).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["ArmState"]


@dataclass(frozen=True, slots=True)
class ArmState:
    """One poll of the arm in SI units (jaws in m and m/s), in the client's joint order.

    ``effort`` is N·m from the measured current by the linear map of JointSpec.current_ma_to_torque (friction not
    included). For the jaws the current→force map is unknown, so their entry is the same map applied to the jaw
    actuator (a torque-equivalent of the motor current, not a gripping force in N).
    A joint whose three replies did not all arrive this cycle has ``fresh`` False and carries its last known values
    (NaN if it never replied).

    ``sent_at`` is, per joint, the time.time() at which the request was written that the oldest of its three values
    answers (NaN: never answered); ``stamp`` is the oldest of them, the time the state describes at the latest.
    """

    stamp: float  # time.time() of the oldest request this state's values answer
    names: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]
    fresh: tuple[bool, ...]
    sent_at: tuple[float, ...] = ()

    def stamp_of(self, names: Sequence[str]) -> float:
        """The oldest request time among the values of ``names`` (NaN if one of them never answered)."""
        index = {name: i for i, name in enumerate(self.names)}
        times = [self.sent_at[index[name]] for name in names] if self.sent_at else [self.stamp]
        return min(times) if all(math.isfinite(t) for t in times) else math.nan

    @property
    def all_fresh(self) -> bool:
        return all(self.fresh)
