"""The ROS loop's dead time, read back from a bag with the driver's serial capture (``capture_serial:=true``).

Every time is the driver's own clock: the publish (source) timestamp of ``/joint_states`` and of the raw writes on
``/driver_node/serial/tx``, each taken right after the driver's read or write. Per state published:

- ``state_to_current_ms``: the state published → the write that carries CURRENT setpoints next, i.e. the time the
  state spends in ROS, the solve and (with ``command_sync: cycle``) the wait for the next cycle;
- ``request_to_current_ms``: the cycle's REQUEST write → that CURRENT write. A joint is sampled when its request
  frame has arrived and takes the new current when its setpoint frame has: both writes carry the joints' frames in
  the same order, at the same baud rate, so for every joint the dead time from its measurement to its new current
  is this interval within the difference of the two frames' wire times (< 1 ms at 115200 baud): the quantity
  ``MPCConfig.delay_steps + delay_fraction`` must model (in periods: ``dead_time_periods``).

Pairing: each CURRENT write belongs to the newest state published before it (a solve slower than a period would be
attributed to the next state — it then shows as a short latency; ``skipped_states`` counts states without a
command of their own). Only packets the driver decodes as frames count (``driver/decoder.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from reach_nnmpc.driver.decoder import StreamDecoder
from reach_nnmpc.driver.protocol import PacketID
from reach_nnmpc.interfaces import JOINT_STATES_TOPIC, SERIAL_TX_TOPIC
from reach_nnmpc.recording.reader import BagReader
from reach_nnmpc.replay.recorded import array_bytes, read_messages

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class CommandLatency:
    state_to_current_ms: FloatArray
    request_to_current_ms: FloatArray
    skipped_states: int
    dt: float

    def summary(self) -> dict[str, Any]:
        def stats(values: FloatArray, name: str) -> dict[str, float]:
            return {f"{name}_p50": float(np.percentile(values, 50)), f"{name}_p99": float(np.percentile(values, 99)),
                    f"{name}_max": float(np.max(values))}

        return {"commands": int(self.state_to_current_ms.size), "skipped_states": self.skipped_states,
                **stats(self.state_to_current_ms, "state_to_current_ms"),
                **stats(self.request_to_current_ms, "request_to_current_ms"),
                "dead_time_periods_p50": float(np.median(self.request_to_current_ms) / 1000.0 / self.dt)}


def command_latency(bag: Path | str, dt: float = 0.05) -> CommandLatency:
    """The latencies of every command in ``bag`` (see the module docstring); ValueError when it cannot tell."""
    reader = BagReader(bag)
    for topic in (SERIAL_TX_TOPIC, JOINT_STATES_TOPIC):
        if topic not in reader.topics:
            raise ValueError(f"{bag}: no {topic} (record the driver with capture_serial:=true)")
    msgs = read_messages(reader, (SERIAL_TX_TOPIC, JOINT_STATES_TOPIC))
    events: list[tuple[int, str]] = []  # (publish time ns, kind)
    for m in msgs[SERIAL_TX_TOPIC]:
        ids = {p.packet_id for p in StreamDecoder().feed(array_bytes(m.value))}
        if PacketID.REQUEST in ids:
            events.append((m.t, "request"))
        if PacketID.CURRENT in ids:
            events.append((m.t, "current"))
    events += [(m.t, "state") for m in msgs[JOINT_STATES_TOPIC]]
    events.sort(key=lambda e: (e[0], e[1] != "request"))
    last_request: int | None = None
    pending: tuple[int, int] | None = None  # (state time, its cycle's request time)
    to_current: list[float] = []
    from_request: list[float] = []
    skipped = 0
    for t, kind in events:
        if kind == "request":
            last_request = t
        elif kind == "state":
            if pending is not None and to_current:  # counted once commanding has begun
                skipped += 1
            pending = (t, last_request if last_request is not None else t)
        elif pending is not None:
            state_t, request_t = pending
            to_current.append((t - state_t) / 1e6)
            from_request.append((t - request_t) / 1e6)
            pending = None
    if not to_current:
        raise ValueError(f"{bag}: no CURRENT setpoint written after a published state (did a controller run?)")
    return CommandLatency(np.asarray(to_current), np.asarray(from_request), skipped, dt)
