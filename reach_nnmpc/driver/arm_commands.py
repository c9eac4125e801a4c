"""The commands of the arm client: modes, current (torque) setpoints, velocity and position setpoints, current
limits, the safe hold, heartbeats. A mixin of :class:`reach_nnmpc.driver.client.ArmClient`, which provides the
link, the joints and ``_write_frames`` (the one place bytes reach the link)."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

from reach_nnmpc.arm import JointSpec
from reach_nnmpc.driver.protocol import FORBIDDEN_PACKET_IDS, Mode, PacketID, encode_float_packet, encode_packet

MM_PER_M = 1000.0
CONFIG_WRITE_GAP_S = 0.05  # the vendor examples leave 50 ms between configuration writes (docs/protocol.md §3.2)


class ArmCommands:
    """Everything the client sends that is not a request. Every frame is built by ``encode_packet`` /
    ``encode_float_packet`` (which refuse the destructive ids) for a configured joint only (never broadcast)."""

    joints: tuple[JointSpec, ...]
    _tx_lock: threading.RLock
    _commanded_mode: dict[int, Mode]

    if TYPE_CHECKING:  # provided by ArmClient, which mixes this class in (no placeholder at run time)

        def _joint(self, device: int | str) -> JointSpec: ...

        def _prepare_tx(self) -> None: ...

        def _write_frames(self, frames: bytes, record: bool = True) -> None: ...

    def set_mode(self, device: int | str, mode: Mode) -> None:
        joint = self._joint(device)
        mode = Mode(mode)
        with self._tx_lock:
            self._write_frames(encode_packet(joint.device_id, PacketID.MODE, (mode,)))
            self._commanded_mode[joint.device_id] = mode

    def send_torques(self, names: Sequence[str], torques: Sequence[float]) -> list[float]:
        """Send CURRENT setpoints for the named joints (N·m → mA, clamped); returns the mA sent, float32-rounded.

        Everything is validated before anything is written: unknown or repeated names, a length mismatch, NaN or
        inf raise ValueError. A device not already commanded into current mode first gets MODE CURRENT; the mode
        switch and the setpoints go out in one write.
        """
        if len(names) != len(torques):
            raise ValueError(f"{len(names)} names but {len(torques)} torques")
        if len(set(names)) != len(names):
            raise ValueError(f"repeated joint names in {list(names)}")
        joints = [self._joint(name) for name in names]
        values = [float(t) for t in torques]
        for joint, torque in zip(joints, values, strict=True):
            if not math.isfinite(torque):
                raise ValueError(f"{joint.name}: non-finite torque {torque!r}")
        currents = [j.command_current_ma(t) for j, t in zip(joints, values, strict=True)]
        with self._tx_lock:
            self._prepare_tx()  # first: a reopen forgets the modes, so the MODE CURRENT below is resent
            switching = [j for j in joints if self._commanded_mode.get(j.device_id) != Mode.CURRENT]
            frames = b"".join(encode_packet(j.device_id, PacketID.MODE, (Mode.CURRENT,)) for j in switching)
            frames += b"".join(
                encode_float_packet(j.device_id, PacketID.CURRENT, c) for j, c in zip(joints, currents, strict=True)
            )
            self._write_frames(frames)
            for joint in switching:
                self._commanded_mode[joint.device_id] = Mode.CURRENT
        return currents

    def set_velocity(self, device: int | str, velocity: float) -> None:
        """A VELOCITY setpoint in rad/s (jaws m/s); the arm clamps it to its limit (D1) and enters velocity mode."""
        joint = self._joint(device)
        native = velocity * MM_PER_M if joint.prismatic else velocity
        with self._tx_lock:
            self._write_frames(encode_float_packet(joint.device_id, PacketID.VELOCITY, native))
            self._commanded_mode[joint.device_id] = Mode.VELOCITY

    def set_position(self, device: int | str, position: float) -> None:
        """A POSITION setpoint in rad (jaws m). Outside the joint's limits it is refused: the arm would ignore it."""
        joint = self._joint(device)
        native = position * MM_PER_M if joint.prismatic else position
        if not (math.isfinite(native) and joint.position_min <= native <= joint.position_max):
            raise ValueError(
                f"{joint.name}: position {position!r} outside [{joint.position_min}, {joint.position_max}]"
                + (" mm" if joint.prismatic else " rad")
            )
        with self._tx_lock:
            self._write_frames(encode_float_packet(joint.device_id, PacketID.POSITION, native))
            self._commanded_mode[joint.device_id] = Mode.POSITION

    def set_current_limits(self, device: int | str, max_ma: float, min_ma: float) -> None:
        """CURRENT_LIMITS [max, min] mA (D1's order, docs/protocol.md §2.1); the arm keeps them within its factory
        limits. Bounds what the joint's own position and velocity loops may draw."""
        joint = self._joint(device)
        if not (math.isfinite(max_ma) and math.isfinite(min_ma) and min_ma <= max_ma):
            raise ValueError(f"{joint.name}: current limits [{max_ma}, {min_ma}] mA are not [max, min]")
        with self._tx_lock:
            self._write_frames(encode_float_packet(joint.device_id, PacketID.CURRENT_LIMITS, max_ma, min_ma))

    def hold_position(self, names: Sequence[str] | None = None) -> None:
        """The safe action: VELOCITY 0 to every (or each named) joint, so the arm's velocity loop holds it.

        Why not MODE POSITION_HOLD (0x1D): D1 lists 0x1D as "position hold", but the older vendor SDK (C4) uses 0x1D
        for DIRECT_CONTROL (docs/protocol.md §2.3), and no source says what current firmware does with it. A zero
        VELOCITY setpoint means the same thing in every document revision, switches the mode by itself (D1), and is
        what libreach and the RKinDLab driver send to stop the arm (§4). It holds against drift only as well as the
        velocity loop does; the driver keeps polling the position.
        """
        joints = self.joints if names is None else tuple(self._joint(n) for n in names)
        with self._tx_lock:
            self._write_frames(b"".join(encode_float_packet(j.device_id, PacketID.VELOCITY, 0.0) for j in joints))
            for joint in joints:
                self._commanded_mode[joint.device_id] = Mode.VELOCITY

    def disable(self) -> None:
        """MODE DISABLE to every joint (control packets are then ignored until another mode is set, D1)."""
        joints = self.joints
        with self._tx_lock:
            self._write_frames(b"".join(encode_packet(j.device_id, PacketID.MODE, (Mode.DISABLE,)) for j in joints))
            for joint in joints:
                self._commanded_mode[joint.device_id] = Mode.DISABLE

    def commanded_mode(self, device: int | str) -> Mode | None:
        """The mode this client last commanded (None: not since the link (re)opened)."""
        return self._commanded_mode.get(self._joint(device).device_id)

    def configure_heartbeat(self, packet_ids: Sequence[int], frequency_hz: int) -> None:
        """Ask every joint to stream ``packet_ids`` at ``frequency_hz`` (0 = off). Optional; the client never
        relies on heartbeats. HEARTBEAT_SET then HEARTBEAT_FREQUENCY per device, 50 ms apart (docs/protocol.md §3.2).
        """
        if not 1 <= len(packet_ids) <= 10 or not 0 <= frequency_hz <= 255:
            raise ValueError("1-10 packet ids and a frequency of 0-255 Hz")
        if not all(0 < pid <= 0xFF and pid not in FORBIDDEN_PACKET_IDS for pid in packet_ids):
            raise ValueError(f"heartbeat ids must be ordinary packet ids, got {list(packet_ids)}")
        padded = bytes(packet_ids) + bytes(10 - len(packet_ids))
        for joint in self.joints:
            self._write_frames(encode_packet(joint.device_id, PacketID.HEARTBEAT_SET, padded))
            time.sleep(CONFIG_WRITE_GAP_S)
            self._write_frames(encode_packet(joint.device_id, PacketID.HEARTBEAT_FREQUENCY, (frequency_hz,)))
            time.sleep(CONFIG_WRITE_GAP_S)
