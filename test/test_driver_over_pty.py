"""The driver (SerialLink + ArmClient) against the device emulator over a real pty, at the real wire rate.

Timing checks are generous on purpose (a shared 2-core machine stalls processes for 50-150 ms at times); the
strict checks are about bytes: on a clean link nothing is lost, and with injected faults every fault the emulator
counts is matched by the decoder's counters.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass

import pytest

from reach_nnmpc.driver.client import ArmClient
from reach_nnmpc.driver.link import SerialLink
from reach_nnmpc.sim.emulator import ArmEmulator
from reach_nnmpc.sim.faults import FaultConfig
from reach_nnmpc.sim.simple_plant import SimplePlant

REPLIES_PER_POLL = 15


@dataclass
class RunFigures:
    cycles: int
    states: int  # poll_state returned a state
    complete: int  # all 15 replies in the cycle
    fresh_per_joint: list[int]
    elapsed: float


def run_cycles(client: ArmClient, rate_hz: float, duration: float, timeout: float) -> RunFigures:
    """The driver's cycle at ``rate_hz``: poll, then sleep to the next tick (an overrun starts the next at once)."""
    period = 1.0 / rate_hz
    figures = RunFigures(0, 0, 0, [0] * len(client.names), 0.0)
    start = next_tick = time.monotonic()
    while time.monotonic() - start < duration:
        state = client.poll_state(timeout=timeout)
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


def settle(client: ArmClient, emulator: ArmEmulator) -> None:
    """Let the last replies arrive and read them, so the emulator's and the client's counts cover the same bytes."""
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        time.sleep(0.05)
        client.drain()
        if client.decoder.stats.bytes_in == emulator.stats.bytes_sent:
            return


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
    # cycle's 45 ms, at most 2 % of cycles may lack a state: on the shared 2-core machine whole-process stalls of
    # 50-150 ms were seen to cost up to three in 200; the link itself loses nothing (asserted below).
    assert slow.states >= slow.cycles - max(2, slow.cycles // 50), slow
    assert slow.cycles >= 0.8 * 20 * 10, slow
    assert slow.complete >= 0.9 * slow.cycles, slow
    # The wire allows ~72 Hz; the bench measures the rate (bench/bench_link.py). Here only a floor that a loaded
    # shared machine still meets: the point is that 50 Hz polling works and loses nothing.
    assert fast.cycles >= 0.5 * 50 * 5, fast
    assert fast.states >= 0.95 * fast.cycles, fast
    assert fast.complete >= 0.7 * fast.cycles, fast

    # Bytes: nothing lost or mangled on a clean link; every request was answered (late or not).
    assert stats["framing_errors"] == stats["length_errors"] == stats["crc_errors"] == 0
    assert stats["resyncs"] == stats["overflow_bytes"] == 0
    assert emulated.bytes_lost == 0 and emulated.decode_errors == 0
    assert stats["bytes_in"] == emulated.bytes_sent
    assert stats["packets"] == emulated.replies_sent == REPLIES_PER_POLL * stats["polls"]
    assert emulated.frames_received == 5 * stats["polls"]  # one REQUEST per device per cycle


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
    assert run.states >= 0.95 * run.cycles, run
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
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline and len(emulator.received(packet_id=0x01, device_id=0x05)) == modes_before:
        time.sleep(0.01)
    assert len(emulator.received(packet_id=0x01, device_id=0x05)) == modes_before + 1
