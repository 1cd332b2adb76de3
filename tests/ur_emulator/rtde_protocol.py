"""RTDE wire format (protocol version 2): package framing, recipe types, value packing.

Every package is ``uint16 size`` (including the 3-byte header), ``uint8 type``, payload; all
big-endian. The variable table below follows UR's RTDE guide (names -> RTDE type names), which is
also what ur_rtde 1.6.5 assumes when it unpacks a data package (it trusts its own table, not the
types the controller answers, so the types here must be the real ones).
"""

from __future__ import annotations

import re
import struct

HEADER = struct.Struct(">HB")

# package types
REQUEST_PROTOCOL_VERSION = ord("V")  # 86
GET_URCONTROL_VERSION = ord("v")  # 118
TEXT_MESSAGE = ord("M")  # 77
DATA_PACKAGE = ord("U")  # 85
CONTROL_PACKAGE_SETUP_OUTPUTS = ord("O")  # 79
CONTROL_PACKAGE_SETUP_INPUTS = ord("I")  # 73
CONTROL_PACKAGE_START = ord("S")  # 83
CONTROL_PACKAGE_PAUSE = ord("P")  # 80

PACKAGE_NAMES = {
    REQUEST_PROTOCOL_VERSION: "REQUEST_PROTOCOL_VERSION",
    GET_URCONTROL_VERSION: "GET_URCONTROL_VERSION",
    TEXT_MESSAGE: "TEXT_MESSAGE",
    DATA_PACKAGE: "DATA_PACKAGE",
    CONTROL_PACKAGE_SETUP_OUTPUTS: "SETUP_OUTPUTS",
    CONTROL_PACKAGE_SETUP_INPUTS: "SETUP_INPUTS",
    CONTROL_PACKAGE_START: "START",
    CONTROL_PACKAGE_PAUSE: "PAUSE",
}

# RTDE type name -> struct format (without the byte-order prefix)
TYPE_FORMATS = {
    "BOOL": "?",
    "UINT8": "B",
    "UINT32": "I",
    "UINT64": "Q",
    "INT32": "i",
    "DOUBLE": "d",
    "VECTOR3D": "3d",
    "VECTOR6D": "6d",
    "VECTOR6INT32": "6i",
    "VECTOR6UINT32": "6I",
}

_V6 = "VECTOR6D"
OUTPUT_TYPES: dict[str, str] = {
    "timestamp": "DOUBLE",
    "target_q": _V6, "target_qd": _V6, "target_qdd": _V6, "target_current": _V6, "target_moment": _V6,
    "actual_q": _V6, "actual_qd": _V6, "actual_current": _V6, "actual_current_window": _V6,
    "joint_control_output": _V6,
    "actual_TCP_pose": _V6, "actual_TCP_speed": _V6, "actual_TCP_force": _V6,
    "target_TCP_pose": _V6, "target_TCP_speed": _V6,
    "actual_digital_input_bits": "UINT64", "joint_temperatures": _V6, "actual_execution_time": "DOUBLE",
    "robot_mode": "INT32", "joint_mode": "VECTOR6INT32", "safety_mode": "INT32", "safety_status": "INT32",
    "actual_tool_accelerometer": "VECTOR3D", "speed_scaling": "DOUBLE", "target_speed_fraction": "DOUBLE",
    "actual_momentum": "DOUBLE", "actual_main_voltage": "DOUBLE", "actual_robot_voltage": "DOUBLE",
    "actual_robot_current": "DOUBLE", "actual_joint_voltage": _V6, "actual_digital_output_bits": "UINT64",
    "runtime_state": "UINT32", "elbow_position": "VECTOR3D", "elbow_velocity": "VECTOR3D",
    "robot_status_bits": "UINT32", "safety_status_bits": "UINT32", "analog_io_types": "UINT32",
    "standard_analog_input0": "DOUBLE", "standard_analog_input1": "DOUBLE",
    "standard_analog_output0": "DOUBLE", "standard_analog_output1": "DOUBLE", "io_current": "DOUBLE",
    "euromap67_input_bits": "UINT32", "euromap67_output_bits": "UINT32",
    "euromap67_24V_voltage": "DOUBLE", "euromap67_24V_current": "DOUBLE",
    "tool_mode": "UINT32", "tool_analog_input_types": "UINT32", "tool_analog_input0": "DOUBLE",
    "tool_analog_input1": "DOUBLE", "tool_output_voltage": "INT32", "tool_output_current": "DOUBLE",
    "tool_temperature": "DOUBLE", "tcp_force_scalar": "DOUBLE",
    "output_bit_registers0_to_31": "UINT32", "output_bit_registers32_to_63": "UINT32",
    "input_bit_registers0_to_31": "UINT32", "input_bit_registers32_to_63": "UINT32",
    "tool_output_mode": "UINT8", "tool_digital_output0_mode": "UINT8", "tool_digital_output1_mode": "UINT8",
    "payload": "DOUBLE", "payload_cog": "VECTOR3D", "payload_inertia": _V6,
    "script_control_line": "UINT32", "ft_raw_wrench": _V6, "joint_position_deviation_ratio": "DOUBLE",
    "collision_detection_ratio": "DOUBLE", "time_scale_source": "UINT8", "actual_current_as_torque": _V6,
}

INPUT_TYPES: dict[str, str] = {
    "speed_slider_mask": "UINT32", "speed_slider_fraction": "DOUBLE",
    "standard_digital_output_mask": "UINT8", "standard_digital_output": "UINT8",
    "configurable_digital_output_mask": "UINT8", "configurable_digital_output": "UINT8",
    "tool_digital_output_mask": "UINT8", "tool_digital_output": "UINT8",
    "standard_analog_output_mask": "UINT8", "standard_analog_output_type": "UINT8",
    "standard_analog_output_0": "DOUBLE", "standard_analog_output_1": "DOUBLE",
    "input_bit_registers0_to_31": "UINT32", "input_bit_registers32_to_63": "UINT32",
    "external_force_torque": _V6, "ft_rtde_input_enable": "BOOL",
}

_REGISTER = re.compile(r"^(input|output)_(int|double|bit)_register_(\d+)$")
_REGISTER_TYPES = {"int": "INT32", "double": "DOUBLE", "bit": "BOOL"}


def _register_type(name: str, direction: str) -> str | None:
    m = _REGISTER.match(name)
    if not m or m.group(1) != direction and direction == "input":
        return None
    kind, index = m.group(2), int(m.group(3))
    if kind == "bit":
        if not 64 <= index <= 127:
            return None
    elif not 0 <= index <= 47:
        return None
    return _REGISTER_TYPES[kind]


def output_type(name: str) -> str | None:
    """RTDE type of an output (controller -> client) variable, ``None`` when unknown.
    Input registers may be read back as outputs too, as on a real controller."""
    if name in OUTPUT_TYPES:
        return OUTPUT_TYPES[name]
    return _register_type(name, "output")


def input_type(name: str) -> str | None:
    """RTDE type of an input (client -> controller) variable, ``None`` when unknown."""
    if name in INPUT_TYPES:
        return INPUT_TYPES[name]
    m = _REGISTER.match(name)
    if not m or m.group(1) != "input":
        return None
    return _register_type(name, "input")


def recipe_struct(types: list[str]) -> struct.Struct:
    return struct.Struct(">" + "".join(TYPE_FORMATS[t] for t in types))


def pack(ptype: int, payload: bytes = b"") -> bytes:
    return HEADER.pack(HEADER.size + len(payload), ptype) + payload


def split_names(text: str) -> list[str]:
    """The comma separated variable list; empty entries (ur_rtde's trailing comma) dropped."""
    return [n.strip() for n in text.split(",") if n.strip()]


class PackageReader:
    """Incremental splitter of a byte stream into (type, payload) packages."""

    def __init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[tuple[int, bytes]]:
        self._buf += data
        out = []
        while len(self._buf) >= HEADER.size:
            size, ptype = HEADER.unpack_from(self._buf)
            if size < HEADER.size:
                raise ValueError(f"bad RTDE package size {size}")
            if len(self._buf) < size:
                break
            out.append((ptype, bytes(self._buf[HEADER.size:size])))
            del self._buf[:size]
        return out
