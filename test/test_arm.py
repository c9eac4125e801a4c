"""``reach_nnmpc.arm``: the one torque → current conversion, and that the driver sends what it gives (clamped,
float32 as on the wire). The tier-2 closed loop's use of it: test_mpc.py (test_closed_loop_default_timing...)."""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
import pytest

from reach_nnmpc.arm import ALPHA5_JOINTS, CONTROLLED_JOINTS, joint_by_name, wire_float32
from reach_nnmpc.driver.protocol import PacketID

E = joint_by_name("axis_e")


def is_float32(value: float) -> bool:
    return float(np.float32(value)) == value


def test_wire_float32_is_the_encoding_of_the_current_packet() -> None:
    for value in (0.1, 1 / 3, 449.99999, -123.456789):
        assert wire_float32(value) == struct.unpack("<f", struct.pack("<f", value))[0]
        assert wire_float32(value) != value  # none of these is a float32: the rounding is real
        assert wire_float32(wire_float32(value)) == wire_float32(value)


@pytest.mark.parametrize("spec", ALPHA5_JOINTS, ids=lambda s: s.name)
def test_command_current_is_clamped_rounded_and_inverted_by_the_applied_torque(spec: Any) -> None:
    torque = 0.37 * spec.torque_limit
    current = spec.command_current_ma(torque)
    assert is_float32(current)
    assert current == pytest.approx(torque / spec.torque_per_amp * 1000.0, rel=1e-7)
    assert spec.applied_torque(torque) == spec.current_ma_to_torque(current)
    assert spec.command_current_ma(10 * spec.torque_limit) == spec.current_limit_ma  # clamped
    assert spec.command_current_ma(-10 * spec.torque_limit) == -spec.current_limit_ma
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError, match=spec.name):
            spec.command_current_ma(bad)


def test_the_driver_sends_the_one_conversion() -> None:
    from reach_nnmpc.driver.client import ArmClient
    from reach_nnmpc.driver.decoder import StreamDecoder
    from reach_nnmpc.driver.link import SerialLink

    written: list[bytes] = []
    link = SerialLink("loop://", on_tx=written.append)  # pyserial's loopback: real bytes through a real port
    with link:
        client = ArmClient(link)
        torques = [1.234567, -2.5, 100.0, 0.0123457]
        sent = client.send_torques(CONTROLLED_JOINTS, torques)
    specs = [joint_by_name(n) for n in CONTROLLED_JOINTS]
    assert sent == [s.command_current_ma(t) for s, t in zip(specs, torques, strict=True)]
    packets = StreamDecoder().feed(b"".join(written))
    on_wire = {p.device_id: p.float() for p in packets if p.packet_id == PacketID.CURRENT}
    assert [on_wire[s.device_id] for s in specs] == sent  # what the arm receives, bit for bit
