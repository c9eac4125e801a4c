"""The HARDWARE_STATUS flags: four bytes A–D, a name per bit (docs/protocol.md §2.4)."""

from __future__ import annotations

__all__ = ["STATUS_FLAG_NAMES", "decode_status_flags"]

# HARDWARE_STATUS bytes A..D (docs/protocol.md §2.4, D1 Table 42; names marked E2 are from libreach only).
STATUS_FLAG_NAMES: tuple[dict[int, str], ...] = (
    {
        0x80: "flash_read_failed",
        0x40: "over_humidity",
        0x20: "over_temperature",
        0x10: "serial_comms_error",
        0x08: "crc_comms_error",
        0x04: "motor_driver_fault",
        0x02: "encoder_position_error",
        0x01: "encoder_not_detected",
    },
    {
        0x80: "axis_conflict",
        0x40: "motor_not_connected",
        0x20: "motor_over_current",
        0x10: "inner_encoder_error",
        0x08: "device_id_conflict",
        0x04: "over_pressure",
        0x02: "driver_over_current_or_under_voltage",
        0x01: "driver_over_temperature",
    },
    {0x10: "jaw_zero_required", 0x08: "service_due", 0x04: "read_protection", 0x02: "encoder_fault_backlash"},
    {
        0x80: "encoder_invalid",
        0x10: "low_supply_voltage",
        0x08: "invalid_firmware",
        0x02: "can_error",
        0x01: "position_report_not_received",
    },
)


def decode_status_flags(data: bytes) -> tuple[str, ...]:
    """Names of the set HARDWARE_STATUS bits; bits no source names come back as ``byteX_bitN``."""
    names: list[str] = []
    for index, byte in enumerate(data[:4]):
        for bit in range(7, -1, -1):
            mask = 1 << bit
            if byte & mask:
                names.append(STATUS_FLAG_NAMES[index].get(mask, f"byte{'ABCD'[index]}_bit{bit}"))
    return tuple(names)
