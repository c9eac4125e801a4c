"""The ROS loop's dead time, read back from a bag with the driver's serial capture (``capture_serial:=true``).

Every time is the driver's own clock: the publish (source) timestamp of ``/joint_states`` and of the raw writes on
``/driver_node/serial/tx``, each taken right after the driver's read or write. Per state published:

- ``state_to_current_ms``: the state published → the write that carries CURRENT setpoints next, i.e. the time the
  state spends in ROS, the solve and (with ``command_sync: cycle``) the wait for the next cycle;
- ``request_to_current_ms``: the cycle's REQUEST write → the last byte of those setpoints on the wire (the write
  time plus the frames' bytes at the baud rate). The arm samples a joint when its request arrives, so this is the
  dead time from the measurement to the new current, the quantity ``MPCConfig.delay_steps + delay_fraction``
  must model (in periods: ``dead_time_periods``).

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
from reach_nnmpc.driver.link import BAUD_RATE, BITS_PER_BYTE_8N1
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


def command_latency(bag: Path | str, dt: float = 0.05, baud: int = BAUD_RATE) -> CommandLatency:
    """The latencies of every command in ``bag`` (see the module docstring); ValueError when it cannot tell."""
    reader = BagReader(bag)
    for topic in (SERIAL_TX_TOPIC, JOINT_STATES_TOPIC):
        if topic not in reader.topics:
            raise ValueError(f"{bag}: no {topic} (record the driver with capture_serial:=true)")
    msgs = read_messages(reader, (SERIAL_TX_TOPIC, JOINT_STATES_TOPIC))
    events: list[tuple[int, str, int]] = []  # (publish time ns, kind, bytes of the current frames)
    for m in msgs[SERIAL_TX_TOPIC]:
        data = array_bytes(m.value)
        packets = StreamDecoder().feed(data)
        ids = {p.packet_id for p in packets}
        if PacketID.REQUEST in ids:
            events.append((m.t, "request", 0))
        if PacketID.CURRENT in ids:
            events.append((m.t, "current", len(data)))
    events += [(m.t, "state", 0) for m in msgs[JOINT_STATES_TOPIC]]
    events.sort(key=lambda e: (e[0], e[1] != "request"))
    byte_s = BITS_PER_BYTE_8N1 / baud
    last_request: int | None = None
    pending: tuple[int, int] | None = None  # (state time, its cycle's request time)
    to_current: list[float] = []
    from_request: list[float] = []
    skipped = 0
    for t, kind, size in events:
        if kind == "request":
            last_request = t
        elif kind == "state":
            if pending is not None and to_current:  # counted once commanding has begun
                skipped += 1
            pending = (t, last_request if last_request is not None else t)
        elif pending is not None:
            state_t, request_t = pending
            to_current.append((t - state_t) / 1e6)
            from_request.append((t - request_t) / 1e6 + size * byte_s * 1000.0)
            pending = None
    if not to_current:
        raise ValueError(f"{bag}: no CURRENT setpoint written after a published state (did a controller run?)")
    return CommandLatency(np.asarray(to_current), np.asarray(from_request), skipped, dt)
