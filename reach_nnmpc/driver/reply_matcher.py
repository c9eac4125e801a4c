"""Which request a reply answers, when the protocol carries no sequence number.

A REQUEST for packet ids (a, b, c) makes the device answer each of them with a packet of its own, and the driver
assumes that a device (and the bus) answers requests in the order they were written (docs/protocol.md §3.1: not
stated by the vendor documents; true of the emulator). The driver knows when it sent each request, so it keeps, per
device, the requests not fully answered yet, oldest first, and gives each reply to the oldest request still waiting
for that packet id. A reply is then stamped with the time of its request, not with the time it was read: replies
held up 0.3 s on the link come out 0.3 s old instead of passing for fresh.

Losses keep the matching aligned instead of shifting it:

- a single reply lost (CRC error, garbage, a dropped frame): when the device answers packet id p of request k,
  whatever it still owed for requests before k is lost (the order of the ids within one request does not matter);
- a whole request lost (the device never saw it): when any device answers request k, whatever any device still
  owes for requests before k is lost. All devices get each request in the same write, so a device still owing
  request k-1 after another answered request k lost it;
- requests older than ``horizon_s`` are given up (a device that died). A reply that matches nothing is not used.

If the ordering assumption fails, a reply is taken for an older request than it answers (an older stamp: safe),
except that a device whose replies trail another device's by more than a request is stamped up to one request
newer than it is (the lost-request rule above). The client's resynchronisation (client.py, ``_Sync``) bounds the
rest.
"""

from __future__ import annotations

import itertools
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

__all__ = ["ReplyMatcher", "Request"]


@dataclass(frozen=True, slots=True)
class Request:
    seq: int  # counts the driver's requests
    sent_wall: float  # time.time() when it was written
    sent_mono: float  # time.monotonic() when it was written


@dataclass(slots=True)
class _Owed:
    request: Request
    packet_ids: list[int]  # still to come, in the order the device sends them


@dataclass(slots=True)
class _Device:
    owed: deque[_Owed] = field(default_factory=deque)


class ReplyMatcher:
    """Per-device FIFO of requests still owed; ``match()`` says which one a reply answers."""

    def __init__(self, device_ids: Iterable[int], horizon_s: float = 1.0) -> None:
        if not horizon_s > 0:
            raise ValueError("horizon_s must be positive")
        self.horizon_s = horizon_s
        self._devices = {device_id: _Device() for device_id in device_ids}
        self._seq = 0
        self.lost = 0  # replies given up as lost
        self.unmatched = 0  # replies that answered no known request

    def sent(self, device_ids: Sequence[int], packet_ids: Sequence[int], sent_wall: float,
             sent_mono: float) -> Request:
        """Record one request of ``packet_ids`` written to each of ``device_ids`` at the given times."""
        self._seq += 1
        request = Request(self._seq, sent_wall, sent_mono)
        for device_id in device_ids:
            device = self._devices[device_id]
            while device.owed and sent_mono - device.owed[0].request.sent_mono > self.horizon_s:
                self.lost += len(device.owed.popleft().packet_ids)
            device.owed.append(_Owed(request, list(packet_ids)))
        return request

    def match(self, device_id: int, packet_id: int) -> Request | None:
        """The request this reply answers (None: no request owed it; the reply is not to be used)."""
        device = self._devices.get(device_id)
        if device is None:
            self.unmatched += 1
            return None
        index = next((i for i, owed in enumerate(device.owed) if packet_id in owed.packet_ids), None)
        if index is None:
            self.unmatched += 1
            return None
        for _ in range(index):  # the device has moved past these: what they still owed is lost
            self.lost += len(device.owed.popleft().packet_ids)
        owed = device.owed[0]
        owed.packet_ids.remove(packet_id)  # the others of this request may still come, in any order
        if not owed.packet_ids:
            device.owed.popleft()
        self._forget_before(owed.request.seq, device_id)
        return owed.request

    def _forget_before(self, seq: int, answered_by: int) -> None:
        for device_id, device in self._devices.items():
            if device_id == answered_by:
                continue
            while device.owed and device.owed[0].request.seq < seq:
                self.lost += len(device.owed.popleft().packet_ids)

    def max_send_gap(self) -> float:
        """The longest time between two consecutive requests still owed (0 with fewer than two): replies come in
        the order and roughly the rhythm of their requests, so a line quiet for longer than this (plus the reply
        time) has nothing more on its way."""
        sent = sorted({owed.request.seq: owed.request.sent_mono for device in self._devices.values()
                       for owed in device.owed}.items())
        return max((b[1] - a[1] for a, b in itertools.pairwise(sent)), default=0.0)

    def owed(self, device_id: int) -> int:
        """Requests the device has not fully answered."""
        return len(self._devices[device_id].owed)

    def reset(self) -> None:
        """Forget every owed request (the link reopened: nothing sent before will be answered)."""
        for device in self._devices.values():
            device.owed.clear()
