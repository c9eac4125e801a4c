"""One ``main()`` for the nodes: init, spin, clear exit codes, and a node always destroyed (its safe exit runs)."""

from __future__ import annotations

import gc
import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from reach_nnmpc.nodes.params import ParameterError


def run_node(name: str, factory: Callable[[], Node], argv: Sequence[str] | None = None) -> int:
    """Spin the node ``factory`` builds until SIGINT / SIGTERM; 2 for a bad parameter (the message names it)."""
    rclpy.init(args=None if argv is None else list(argv))
    node: Node | None = None
    try:
        node = factory()
        # Start-up (rclpy, numpy, torch for the model file, the compiled kernel) leaves ~2·10^5 long-lived objects,
        # and a full (generation-2) collection scans all of them: 75–106 ms, against 11–13 ms once they are frozen
        # (bench/bench_gc.py, 3 runs each), time a solve or a driver cycle would lose. Frozen objects are never
        # scanned again; the collector still runs for what the loop creates.
        gc.collect()
        gc.freeze()
        rclpy.spin(node)
    except ParameterError as exc:
        print(f"{name}: bad parameter: {exc}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):  # SIGINT / SIGTERM: a normal stop
        pass
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
