"""The step cases the controller is checked on: the seed paper's two payload cases ("Controller evaluation"; the
start poses are the ones this project first tuned on) and the same step as the wrench case without payload.
Payload name → (start, reference) in rad, joints E, D, C, B. One definition for the demo, the solver bench and
the tuning search."""

from __future__ import annotations

PAPER_CASES: dict[str, tuple[tuple[float, ...], tuple[float, ...]]] = {
    "wrench": ((1.2, 1.3, 1.1, 1.1), (1.7, 1.8, 1.6, 1.6)),
    "weights": ((2.0, 1.5, 1.1, 1.7), (2.5, 2.0, 1.6, 2.2)),
    "none": ((1.2, 1.3, 1.1, 1.1), (1.7, 1.8, 1.6, 1.6)),
}
