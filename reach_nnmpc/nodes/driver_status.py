"""driver_node's /diagnostics status: what the link, the loop and the arm report, and one level and message."""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from reach_nnmpc.interfaces import DRIVER_STATUS_NAME

if TYPE_CHECKING:
    from reach_nnmpc.nodes.driver_node import DriverNode


def driver_status(node: DriverNode, lifecycle: str) -> DiagnosticStatus:
    """The status for one diagnostics period (consumes the node's per-period windows: state ages, partial
    cycles). ``lifecycle``: the node's lifecycle state label."""
    now = time.monotonic()
    node.rate_window = [t for t in node.rate_window if now - t <= 5.0]
    rate = len(node.rate_window) / 5.0
    loop, client, link = node.loop, node.client, node.link
    counters = loop.counters
    partial = counters.partial_cycles - node.partial_at_last_diagnostics
    node.partial_at_last_diagnostics = counters.partial_cycles
    joints: dict[str, str] = {}
    faults = []
    for name in client.names:
        flags = client.status_flags(name)
        temperature, voltage = client.health(name)
        joints[f"{name}_status"] = "none reported" if not flags else ",".join(flags)
        joints[f"{name}_temperature_c"] = "unknown" if temperature is None else f"{temperature:.1f}"
        joints[f"{name}_voltage_v"] = "unknown" if voltage is None else f"{voltage:.2f}"
        if flags:
            faults.append(f"{name}: {','.join(flags)}")
    ages, node.ages = node.ages, []
    age = max(ages) if ages else math.nan
    level, message = DiagnosticStatus.OK, "ok"
    if not link.connected:
        reason = link.open_error
        level, message = DiagnosticStatus.ERROR, f"serial link down ({node.port})" + (f": {reason}" if reason else "")
    elif age > loop.command_timeout:
        level, message = DiagnosticStatus.ERROR, (
            f"states {age:.3f} s old (beyond command_timeout {loop.command_timeout} s): commands refused")
    elif loop.state_stale:
        level, message = DiagnosticStatus.ERROR, "a controlled joint is not answering: commands refused"
    elif faults:
        level, message = DiagnosticStatus.ERROR, "hardware fault: " + "; ".join(faults)
    elif lifecycle != "active":
        level, message = DiagnosticStatus.WARN, f"{lifecycle}: commands refused (activate the driver to command)"
    elif age > node.max_state_age:
        level, message = DiagnosticStatus.WARN, f"states {age:.3f} s old (max_state_age {node.max_state_age} s)"
    elif rate < 0.8 * node.rate_hz:
        level, message = DiagnosticStatus.WARN, f"state rate {rate:.1f} Hz below {node.rate_hz} Hz"
    elif partial:
        level, message = DiagnosticStatus.WARN, f"{partial} cycles with missing replies"
    values = {
        "port": node.port,
        "lifecycle_state": lifecycle,
        "command_timeout": str(loop.command_timeout),
        "command_sync": node.command_sync,
        "safe_action": loop.safe_action.value,
        "reply_timeout": str(loop.reply_timeout),
        **{f"{j.name}_torque_per_amp": f"{j.torque_per_amp:.6g}" for j in node.controlled},
        **{f"{j.name}_current_limit_ma": f"{j.current_limit_ma:.6g}" for j in node.controlled},
        "link_up": str(link.connected),
        "link_error": link.open_error or "",
        "state_rate_hz": f"{rate:.2f}",
        "state_age_s": "none published" if not ages else f"{age:.4f}",  # the oldest since the last report
        "state_age_median_s": "none published" if not ages else f"{sorted(ages)[len(ages) // 2]:.4f}",
        "max_state_age": str(node.max_state_age),
        "cycles": str(counters.cycles),
        "states_published": str(counters.states_published),
        "missed_cycles": str(counters.missed_cycles),
        "partial_cycles": str(counters.partial_cycles),
        "commands_applied": str(counters.commands_applied),
        "commands_clamped": str(counters.commands_clamped),
        "stale_commands_dropped": str(counters.stale_commands_dropped),
        "watchdog_trips": str(counters.watchdog_trips),
        "stale_state_trips": str(counters.stale_state_trips),
        "gripper_commands": str(counters.gripper_commands),
        **{f"rejected_{k}": str(v) for k, v in counters.rejected.items()},
        **{k: str(v) for k, v in client.stats.items()},
        **joints,
        **node.device_info,
    }
    return DiagnosticStatus(level=level, name=DRIVER_STATUS_NAME, message=message, hardware_id=node.port,
                            values=[KeyValue(key=k, value=v) for k, v in values.items()])
