"""What the arm client asks the devices about themselves: :meth:`info` (serial and model numbers, firmware,
temperature, voltage, current limits, status flags), and the last health and status a device reported.

A mixin of :class:`reach_nnmpc.driver.client.ArmClient`, like :mod:`reach_nnmpc.driver.arm_commands`: the client
keeps the receiving, the dispatch (which files these replies in ``_info`` and ``_status``) and ``_write_frames``;
this module turns what was filed into :class:`~reach_nnmpc.driver.device_info.DeviceInfo`.
"""

from __future__ import annotations

import math
import threading
import time
from typing import TYPE_CHECKING

from reach_nnmpc.arm import JointSpec
from reach_nnmpc.driver.device_info import ArmInfo, DeviceInfo
from reach_nnmpc.driver.protocol import Packet, PacketID, encode_packet
from reach_nnmpc.driver.status_flags import decode_status_flags

INFO_PACKETS: tuple[int, ...] = (
    PacketID.SERIAL_NUMBER,
    PacketID.MODEL_NUMBER,
    PacketID.SOFTWARE_VERSION,
    PacketID.INTERNAL_TEMPERATURE,
    PacketID.VOLTAGE,
    PacketID.CURRENT_LIMITS,
    PacketID.HARDWARE_STATUS,
)


class ArmInfoQueries:
    """The client's device-information requests and what the devices last reported about themselves."""

    joints: tuple[JointSpec, ...]
    _rx_lock: threading.RLock
    _info: dict[tuple[int, int], Packet]
    _status: dict[int, tuple[float, bytes]]

    if TYPE_CHECKING:  # provided by ArmClient, which mixes this class in (no placeholder at run time)

        def _joint(self, device: int | str) -> JointSpec: ...

        def _receive(self, wait: bool) -> list[Packet]: ...

        def _write_frames(self, frames: bytes, record: bool = True) -> None: ...

    def info(self, timeout: float = 0.5) -> ArmInfo:
        """Serial and model numbers, firmware, temperature, voltage, current limits and status flags per device.

        HARDWARE_STATUS is requested too, but a device that does not answer it keeps the last unsolicited one.
        Raises LinkDownError (an OSError) if the link is down.
        """
        with self._rx_lock:
            self._receive(wait=False)
            for joint in self.joints:
                for pid in INFO_PACKETS:
                    self._info.pop((joint.device_id, pid), None)
            requested_at = time.time()
            self._write_frames(
                b"".join(encode_packet(j.device_id, PacketID.REQUEST, INFO_PACKETS) for j in self.joints),
                record=False,
            )
            pending = {(j.device_id, pid) for j in self.joints for pid in INFO_PACKETS}
            deadline = time.monotonic() + timeout
            while pending and time.monotonic() < deadline:
                for packet in self._receive(wait=True):
                    pending.discard((packet.device_id, packet.packet_id))
            return ArmInfo(requested_at, tuple(self._device_info(j) for j in self.joints))

    def _device_info(self, joint: JointSpec) -> DeviceInfo:
        def floats(pid: int) -> tuple[float, ...]:
            packet = self._info.get((joint.device_id, pid))
            return packet.floats() if packet is not None else ()

        def number(pid: int) -> int | None:
            values = floats(pid)
            return round(values[0]) if values and math.isfinite(values[0]) else None

        version = self._info.get((joint.device_id, PacketID.SOFTWARE_VERSION))
        status = self._status.get(joint.device_id)
        status_bytes = status[1] if status is not None else None
        limits = floats(PacketID.CURRENT_LIMITS)
        temperature = floats(PacketID.INTERNAL_TEMPERATURE)
        voltage = floats(PacketID.VOLTAGE)
        return DeviceInfo(
            device_id=joint.device_id,
            name=joint.name,
            serial_number=number(PacketID.SERIAL_NUMBER),
            model_number=number(PacketID.MODEL_NUMBER),
            software_version=(
                (version.data[0], version.data[1], version.data[2])
                if version is not None and len(version.data) >= 3
                else None
            ),
            temperature_c=temperature[0] if temperature else None,
            voltage_v=voltage[0] if voltage else None,
            current_limits_ma=(limits[0], limits[1]) if len(limits) >= 2 else None,
            status_flags=decode_status_flags(status_bytes) if status_bytes is not None else None,
            status_bytes=status_bytes,
        )

    def joint_name(self, device_id: int) -> str:
        """The configured joint of a device id."""
        return self._joint(device_id).name

    def health(self, device: int | str) -> tuple[float | None, float | None]:
        """The last temperature [°C] and voltage [V] a device reported (None: not yet)."""
        joint = self._joint(device)

        def value(pid: int) -> float | None:
            packet = self._info.get((joint.device_id, pid))
            return packet.float() if packet is not None and len(packet.data) >= 4 else None

        return value(PacketID.INTERNAL_TEMPERATURE), value(PacketID.VOLTAGE)

    def status_flags(self, device: int | str) -> tuple[str, ...] | None:
        """Flag names of the last HARDWARE_STATUS from a device (None: none seen, i.e. no fault reported)."""
        status = self._status.get(self._joint(device).device_id)
        return decode_status_flags(status[1]) if status is not None else None
