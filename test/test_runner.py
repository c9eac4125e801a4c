"""``nodes.runner.run_node``, with the real rclpy: exit codes, and the start-up heap frozen before the loop spins."""

from __future__ import annotations

import gc
from collections.abc import Iterator

import pytest
from rclpy.node import Node

from reach_nnmpc.nodes.params import ParameterError
from reach_nnmpc.nodes.runner import run_node


@pytest.fixture
def unfrozen() -> Iterator[None]:
    gc.unfreeze()
    yield
    gc.unfreeze()  # give the rest of the test session its collector back


class _StopsOnFirstTick(Node):
    """A node whose first timer tick records what the spinning loop sees, then stops it as SIGINT would."""

    frozen_at_spin: int = -1

    def __init__(self) -> None:
        super().__init__("runner_probe")
        self.create_timer(0.01, self._tick)

    def _tick(self) -> None:
        type(self).frozen_at_spin = gc.get_freeze_count()
        raise KeyboardInterrupt


def test_start_up_objects_are_frozen_before_the_loop_spins(unfrozen: None) -> None:
    assert gc.get_freeze_count() == 0
    assert run_node("runner_probe", _StopsOnFirstTick, []) == 0  # SIGINT: a normal stop
    # Full collections would otherwise scan rclpy's, numpy's and torch's objects inside a control period.
    assert _StopsOnFirstTick.frozen_at_spin > 10_000


def test_a_bad_parameter_exits_2_and_names_it(unfrozen: None, capsys: pytest.CaptureFixture[str]) -> None:
    def bad() -> Node:
        raise ParameterError("parameter 'rate_hz' must be > 0, got -1.0")

    assert run_node("probe", bad, []) == 2
    assert "probe: bad parameter: parameter 'rate_hz'" in capsys.readouterr().err
