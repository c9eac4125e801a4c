"""What a replay found: the reports of the driver and the controller replays, and how they print.

A report lists every :class:`Difference` between the replay and the recording, with the counts of what was
compared; ``ok`` says whether the replay passed, ``format()`` is the text ``reach-nnmpc replay`` prints and
``as_dict()`` its ``--json``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

COMMAND_ATOL = 1e-6
"""N·m: the controller replay's tolerance on a command (checked mode: from the recorded plan; exact: re-solved)."""


@dataclass(frozen=True)
class Difference:
    """One place where the replay differs from the recording."""

    # driver: write | state | missing_state | extra_state | applied | counter | unsent | schedule;
    # controller: command | cost | bounds | constraint | warm_start | fallback | memory | published | model | state
    kind: str
    index: int  # write index, state index (recorded /joint_states order), diagnostics index, solve index
    time_s: float  # seconds since the first serial message of the capture (controller: since the first solve)
    field: str  # e.g. position[axis_d], bytes, crc_errors, u[axis_e]
    expected: Any
    got: Any

    def __str__(self) -> str:
        return f"{self.kind} #{self.index} t={self.time_s:.3f}s {self.field}: expected {self.expected}, got {self.got}"


def _format_diffs(differences: Sequence[Difference], limit: int) -> list[str]:
    lines = [f"  {d}" for d in differences[:limit]]
    if len(differences) > limit:
        lines.append(f"  ... and {len(differences) - limit} more")
    return lines


@dataclass
class DriverReplayReport:
    bag: str
    writes_recorded: int = 0
    writes_made: int = 0
    polls: int = 0
    commands: int = 0
    command_sources: dict[str, int] = field(default_factory=dict)
    states_recorded: int = 0
    states_compared: int = 0
    values_compared: int = 0
    values_unverifiable: int = 0
    max_state_diff: float = 0.0
    applied_compared: int = 0
    diagnostics_compared: int = 0
    port_mismatches: int = 0
    clock_adjustments: int = 0  # watchdog decisions within WATCHDOG_JITTER_S of the timeout, taken as recorded
    decoder_totals: dict[str, int] = field(default_factory=dict)
    recorded_decoder_totals: dict[str, int] = field(default_factory=dict)  # first → last recorded diagnostics
    replayed_decoder_totals: dict[str, int] = field(default_factory=dict)  # the replay over the same cycles
    notes: list[str] = field(default_factory=list)
    differences: list[Difference] = field(default_factory=list)
    truncated_states: int | None = None  # set when a file of the bag was cut short: the states it still holds
    expected_states: int | None = None  # ... and how many metadata.yaml lists (None: unknown)

    @property
    def ok(self) -> bool:
        return not self.differences

    @property
    def truncated(self) -> str | None:
        """``truncated: N states of M`` when the bag was cut short (what was compared is only a part)."""
        if self.truncated_states is None:
            return None
        of = "an unknown number (no metadata.yaml)" if self.expected_states is None else str(self.expected_states)
        return f"truncated: {self.truncated_states} states of {of}"

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["ok"] = self.ok
        out["truncated"] = self.truncated
        return out

    def format(self, limit: int = 20) -> str:
        verdict = "OK" if self.ok else f"{len(self.differences)} difference(s)"
        lines = [
            f"driver replay of {self.bag}: {verdict}" + (f" ({self.truncated})" if self.truncated else ""),
            f"  writes {self.writes_made} made / {self.writes_recorded} recorded (polls {self.polls}, commands "
            f"{self.commands} from {self.command_sources}); port mismatches {self.port_mismatches}",
            f"  states {self.states_compared} compared of {self.states_recorded} recorded, {self.values_compared} "
            f"values (max |diff| {self.max_state_diff:g}, {self.values_unverifiable} not verifiable), applied "
            f"torques {self.applied_compared}, diagnostics {self.diagnostics_compared}, watchdog clock "
            f"adjustments {self.clock_adjustments}",
            f"  decoder (replay, whole capture): {self.decoder_totals}",
        ]
        if self.recorded_decoder_totals:
            lines.append(f"  decoder between the first and last recorded /diagnostics: recorded "
                         f"{self.recorded_decoder_totals}, replayed {self.replayed_decoder_totals}")
        lines += [f"  note: {n}" for n in self.notes]
        lines += _format_diffs(self.differences, limit)
        return "\n".join(lines)


@dataclass
class ControllerReplayReport:
    """The controller replay (replay/controller.py): ``checked`` (portable) or ``exact`` (same machine)."""

    bag: str
    model: str
    mode: str = "checked"
    solves_recorded: int = 0
    solves_compared: int = 0
    solves_skipped: int = 0  # exact mode: cut by the wall clock with a solver whose budget cannot be replayed
    warm_starts_compared: int = 0  # checked mode: solves whose warm start was feasible (the plan must beat it)
    max_cost_rel_diff: float = 0.0
    max_command_diff: float = 0.0
    max_memory_rel_diff: float = 0.0
    config: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    differences: list[Difference] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.solves_compared > 0 and not self.differences

    def kinds(self) -> dict[str, int]:
        """How many differences of each kind (cost, command, memory, warm_start, bounds, constraint, ...)."""
        out: dict[str, int] = {}
        for d in self.differences:
            out[d.kind] = out.get(d.kind, 0) + 1
        return out

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["ok"] = self.ok
        return out

    def format(self, limit: int = 20) -> str:
        lines = [
            f"controller replay of {self.bag} ({self.mode}, model {self.model}): {'OK' if self.ok else 'DIFFERS'}",
            f"  solves {self.solves_compared} compared of {self.solves_recorded} recorded"
            + (f", {self.solves_skipped} skipped (cut by the wall clock)" if self.solves_skipped else ""),
            f"  max |u - recorded| {self.max_command_diff:.3g} N·m"
            + (f"; recorded plans' cost: max relative difference {self.max_cost_rel_diff:.3g}; memory "
               f"{self.max_memory_rel_diff:.3g}; {self.warm_starts_compared} warm starts compared"
               if self.mode == "checked" else ""),
        ]
        if self.differences:
            lines.append(f"  differences by kind: {self.kinds()}")
        lines += [f"  note: {n}" for n in self.notes]
        lines += _format_diffs(self.differences, limit)
        return "\n".join(lines)
