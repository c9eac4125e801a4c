"""The driver (SerialLink + ArmClient) against the device emulator over a real pty, at the real wire rate.

Timing checks are generous on purpose (a shared 2-core machine stalls processes for 50-150 ms at times), and a cycle
that a stall explains is told apart from one the driver lost (see ``stalled``); the strict checks are about bytes: on
a clean link nothing is lost, and with injected faults every fault the emulator counts is matched by the decoder's
counters.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import pytest

from reach_nnmpc.driver.client import ArmClient
from reach_nnmpc.driver.link import SerialLink
from reach_nnmpc.driver.protocol import PacketID
from reach_nnmpc.sim.emulator import ArmEmulator
from reach_nnmpc.sim.faults import FaultConfig
from reach_nnmpc.sim.simple_plant import SimplePlant

from waits import wait_for

REPLIES_PER_POLL = 15


@dataclass
class RunFigures:
    cycles: int
    states: int  # poll_state returned a state
    complete: int  # all 15 replies in the cycle
    fresh_per_joint: list[int]
    elapsed: float
    polls: list[tuple[int, float, float, bool]] = field(default_factory=list, repr=False)  # (poll, start, end, state?)

    @property
    def missed(self) -> int:
        return self.cycles - self.states


def run_cycles(client: ArmClient, rate_hz: float, duration: float, timeout: float) -> RunFigures:
    """The driver's cycle at ``rate_hz``: poll, then sleep to the next tick (an overrun starts the next at once)."""
    period = 1.0 / rate_hz
    figures = RunFigures(0, 0, 0, [0] * len(client.names), 0.0)
    first_poll = client.stats["polls"]
    start = next_tick = time.monotonic()
    while time.monotonic() - start < duration:
        poll_start = time.monotonic()
        state = client.poll_state(timeout=timeout)
        figures.polls.append((first_poll + figures.cycles, poll_start, time.monotonic(), state is not None))
        figures.cycles += 1
        if state is not None:
            figures.states += 1
            figures.complete += state.all_fresh
            for index, fresh in enumerate(state.fresh):
                figures.fresh_per_joint[index] += fresh
        next_tick += period
        now = time.monotonic()
        if next_tick > now:
            time.sleep(next_tick - now)
        else:
            next_tick = now
    figures.elapsed = time.monotonic() - start
    return figures


def stalled(figures: RunFigures, emulator: ArmEmulator, client: ArmClient, timeout: float) -> int:
    """How many of the cycles without a state a stall of the shared machine explains, rather than the driver.

    A cycle shows a stall when the device read its first REQUEST more than half the timeout after the poll began
    (normally ~1 ms: the emulator's threads were descheduled), or when the poll ran over twice its timeout (the whole
    process was). A stall costs the cycles around it too (a writer stalled after reading the request, a backlog of
    late replies ahead of the next ones), so a missed cycle counts as stalled when it or a cycle at most two away
    shows one. A driver that loses sync misses cycles with no stall near them.
    """
    first_device = client.joints[0].device_id
    handled = [
        t for t, p in list(emulator.received_log) if p.packet_id == PacketID.REQUEST and p.device_id == first_device
    ]
    shows_stall = [
        poll >= len(handled) or handled[poll] - start > timeout / 2 or end - start > 2 * timeout
        for poll, start, end, _ in figures.polls
    ]
    return sum(
        1
        for index, (_, _, _, state) in enumerate(figures.polls)
        if not state and any(shows_stall[max(0, index - 2) : index + 3])
    )


def settle(client: ArmClient, emulator: ArmEmulator) -> None:
    """Wait until the emulator has read every request and sent every reply and the client has read every byte sent,
    so both sides' counts cover the same traffic. Asked twice in a row, since the emulator counts a reply as sent
    just before it writes the reply's last bytes."""
    polls = client.stats["polls"] - client.stats["drain_polls"]  # a poll during a drain writes no request
    deadline = time.monotonic() + 5.0
    held = False
    while time.monotonic() < deadline:
        time.sleep(0.05)
        client.drain()
        emulated = emulator.stats
        done = (
            emulated.frames_received == 5 * polls
            and emulated.replies_sent == REPLIES_PER_POLL * polls
            and client.decoder.stats.bytes_in == emulated.bytes_sent
        )
        if done and held:
            return
        held = done


@pytest.fixture
def emulator_and_client(request: pytest.FixtureRequest) -> Iterator[tuple[ArmEmulator, ArmClient]]:
    faults: FaultConfig = getattr(request, "param", FaultConfig())
    emulator = ArmEmulator(SimplePlant(), faults=faults, seed=1)
    path = emulator.start()
    link = SerialLink(path, reconnect_interval=0.1)
    link.open()
    try:
        yield emulator, ArmClient(link)
    finally:
        link.close()
        emulator.stop()


def test_clean_link_20_hz_then_50_hz(emulator_and_client: tuple[ArmEmulator, ArmClient]) -> None:
    emulator, client = emulator_and_client
    slow = run_cycles(client, 20.0, 10.0, timeout=0.045)
    fast = run_cycles(client, 50.0, 5.0, timeout=0.019)
    settle(client, emulator)
    stats, emulated = client.stats, emulator.stats

    # No missed cycle on the link: every request is answered (the byte and packet counts below). Within the
    # cycle's 45 ms, a cycle may lack a state when the shared 2-core machine stalls the device or the process (stalls
    # of 50-150 ms were seen to cost up to three cycles in 200); those are counted apart, and of the rest at most
    # 2 % may miss. A driver that loses sync misses without a stall to explain it.
    slow_stalled = stalled(slow, emulator, client, timeout=0.045)
    assert slow.missed - slow_stalled <= max(2, slow.cycles // 50), (slow_stalled, slow)
    assert slow.cycles >= 0.8 * 20 * 10, slow
    assert slow.complete >= 0.9 * slow.cycles, slow
    # The wire allows ~72 Hz; the bench measures the rate (bench/bench_link.py). Here only a floor that a loaded
    # shared machine still meets: the point is that 50 Hz polling works and loses nothing.
    assert fast.cycles >= 0.5 * 50 * 5, fast
    fast_stalled = stalled(fast, emulator, client, timeout=0.019)
    assert fast.missed - fast_stalled <= 0.05 * fast.cycles, (fast_stalled, fast)
    assert fast.complete >= 0.7 * fast.cycles, fast

    # Bytes: nothing lost or mangled on a clean link; every request was answered (late or not).
    assert stats["framing_errors"] == stats["length_errors"] == stats["crc_errors"] == 0
    assert stats["resyncs"] == stats["overflow_bytes"] == 0
    assert emulated.bytes_lost == 0 and emulated.decode_errors == 0
    assert stats["bytes_in"] == emulated.bytes_sent
    # a poll during a drain (the client resynchronising after late replies, on a stalled machine) writes no request
    requested = stats["polls"] - stats["drain_polls"]
    assert stats["packets"] == emulated.replies_sent == REPLIES_PER_POLL * requested
    assert emulated.frames_received == 5 * requested  # one REQUEST per device per cycle


FAULTS_5_PERCENT = FaultConfig(garbage_rate=0.05, corrupt_rate=0.05)


@pytest.mark.parametrize("emulator_and_client", [FAULTS_5_PERCENT], indirect=True)
def test_garbage_and_corrupt_frames_are_all_counted(emulator_and_client: tuple[ArmEmulator, ArmClient]) -> None:
    emulator, client = emulator_and_client
    run = run_cycles(client, 20.0, 5.0, timeout=0.045)
    settle(client, emulator)
    stats, emulated = client.stats, emulator.stats
    injected = emulated.faults
    garbage, corrupt = injected.get("garbage", 0), injected.get("corrupt", 0)
    assert garbage > 0 and corrupt > 0, injected

    # States keep coming: a corrupt frame costs one reply, so a joint is fresh in ~0.95^3 of cycles.
    run_stalled = stalled(run, emulator, client, timeout=0.045)
    assert run.missed - run_stalled <= 0.05 * run.cycles, (run_stalled, run)
    assert min(run.fresh_per_joint) >= 0.7 * run.cycles, run

    # Every byte the emulator sent reached the decoder, and every fault shows in its counters. Per frame: corrupt
    # alone -> one CRC error, no packet; garbage alone -> the frame is recovered by trimming (a resync), and any 0x00
    # inside the garbage cuts off a chunk that is one error; both -> one error of whichever kind the whole chunk
    # fails with. Both on one frame happens for ~5% of each, hence the 0.8 below.
    errors = stats["framing_errors"] + stats["length_errors"] + stats["crc_errors"]
    assert emulated.bytes_lost == 0 and stats["bytes_in"] == emulated.bytes_sent
    assert stats["packets"] == emulated.replies_sent - corrupt  # every corrupt frame rejected, nothing else lost
    assert corrupt <= errors <= corrupt + 4 * garbage  # at most 4 non-empty chunks in 8 garbage bytes
    assert stats["crc_errors"] >= 0.8 * corrupt - 2
    assert 0.8 * garbage - 2 <= stats["resyncs"] <= garbage


def test_unplug_and_replug_recover_without_recreating_the_client(
    emulator_and_client: tuple[ArmEmulator, ArmClient],
) -> None:
    emulator, client = emulator_and_client
    assert run_cycles(client, 20.0, 0.5, timeout=0.045).complete > 0
    client.send_torques(["axis_e"], [0.5])
    emulator.unplug()
    unplugged = run_cycles(client, 20.0, 0.5, timeout=0.045)
    assert unplugged.states == 0
    assert not client.link.connected and client.stats["link_disconnects"] == 1
    emulator.replug()
    deadline = time.monotonic() + 5.0
    state = None
    while time.monotonic() < deadline and not (state is not None and state.all_fresh):
        state = client.poll_state(timeout=0.045)
        time.sleep(0.02)
    assert state is not None and state.all_fresh
    stats = client.stats
    assert stats["link_reconnects"] == 1 and stats["stream_restarts"] == 1
    assert client.commanded_mode("axis_e") is None  # forgotten across the reopen: MODE CURRENT will be resent
    modes_before = len(emulator.received(packet_id=0x01, device_id=0x05))
    client.send_torques(["axis_e"], [0.5])
    wait_for(lambda: len(emulator.received(packet_id=0x01, device_id=0x05)) != modes_before, timeout=2.0)
    assert len(emulator.received(packet_id=0x01, device_id=0x05)) == modes_before + 1
