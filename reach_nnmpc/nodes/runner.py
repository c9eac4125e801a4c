"""One ``main()`` for the nodes: init, spin, clear exit codes, and a node always destroyed (its safe exit runs).

Why the signals are ours, not rclpy's: rclpy's own SIGINT/SIGTERM handler shuts the context down at once, from
wherever the main thread is, and a timer callback that is publishing at that moment (or runs once more before the
executor notices) raises ``RCLError: ... context is invalid``: a traceback and exit code 1 instead of a clean stop.
Here a signal only sets a flag; the spin loop ends between callbacks, the node is destroyed while the context is
still valid (so its safe exit can still talk to the arm and log), and only then is rclpy shut down.
"""

from __future__ import annotations

import gc
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from types import FrameType

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from reach_nnmpc.nodes.params import ParameterError

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
SPIN_SLICE_S = 0.1  # longest a stop request waits for the executor to come back


@contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An event set by SIGINT or SIGTERM while the block runs (the previous handlers are restored after)."""
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in STOP_SIGNALS}
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def init_without_signal_handlers(argv: Sequence[str] | None) -> None:
    rclpy.init(args=None if argv is None else list(argv), signal_handler_options=SignalHandlerOptions.NO)


def spin_until(node: Node, stop: threading.Event) -> None:
    """Run ``node``'s callbacks until ``stop`` is set or rclpy is shut down from elsewhere."""
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while not stop.is_set() and node.context.ok():
            executor.spin_once(timeout_sec=SPIN_SLICE_S)
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)


def run_node(name: str, factory: Callable[[], Node], argv: Sequence[str] | None = None) -> int:
    """Spin the node ``factory`` builds until SIGINT / SIGTERM; 2 for a bad parameter (the message names it)."""
    with stop_on_signals() as stop:
        init_without_signal_handlers(argv)
        node: Node | None = None
        try:
            node = factory()
            # Start-up (rclpy, numpy, torch for the model file, the compiled kernel) leaves ~2·10^5 long-lived
            # objects, and a full (generation-2) collection scans all of them: 75–106 ms, against 11–13 ms once they
            # are frozen (bench/bench_gc.py, 3 runs each), time a solve or a driver cycle would lose. Frozen objects
            # are never scanned again; the collector still runs for what the loop creates.
            gc.collect()
            gc.freeze()
            spin_until(node, stop)
        except ParameterError as exc:
            print(f"{name}: bad parameter: {exc}", file=sys.stderr)
            return 2
        except (KeyboardInterrupt, ExternalShutdownException):  # a stop that came another way: still normal
            pass
        finally:
            if node is not None:
                node.destroy_node()
            if rclpy.ok():
                rclpy.shutdown()
    return 0
