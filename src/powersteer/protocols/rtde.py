"""UR Real-Time Data Exchange (RTDE, TCP 30004), protocol version 2: pure codecs.

Wire facts (see the project's protocol notes, section 1):

- every package is ``uint16 package_size`` + ``uint8 package_type`` + payload, big-endian; the size counts
  the 3-byte header (RTDE guide; UR's Python client ``ControlHeader``: ``struct ">HB"``);
- all values are big-endian (network order), packed back to back with no padding;
- a data package ``'U'`` is ``uint8 recipe_id`` followed by the recipe's values in recipe order;
- an output/input setup reply is ``uint8 recipe_id`` + the comma-separated type names in request order,
  where an unknown name is ``NOT_FOUND`` (and a register owned elsewhere ``IN_USE``), making the recipe
  invalid (recipe id 0);
- ur_rtde 1.6.5 ends its setup name lists with a trailing comma; UR's Python client does not. Decoders here
  ignore one empty last item.

The field tables :data:`OUTPUT_FIELDS` and :data:`INPUT_FIELDS` are the names and types of the RTDE guide
and of the Universal Robots Client Library (``src/rtde/data_package.cpp``, ``g_type_list``), plus three names
that ur_rtde 1.6.5's receive interface knows (``actual_qdd``, ``actual_current_as_torque``,
``actual_moment``; their names are in its state table but their types are not given by any source read:
VECTOR6D is inferred from them being per-joint quantities and from ur_rtde decoding every 6-vector that is
not ``joint_mode`` as six doubles). ``STRING`` appears in the guide's type table but only in setup messages.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, NamedTuple

from ._stream import StreamDecoder

__all__ = [
    "HEADER",
    "HEADER_SIZE",
    "MAX_PACKAGE_SIZE",
    "PROTOCOL_VERSION",
    "PackageType",
    "MessageLevel",
    "TYPE_FORMATS",
    "TYPE_SIZES",
    "NOT_FOUND",
    "IN_USE",
    "OUTPUT_FIELDS",
    "INPUT_FIELDS",
    "Packet",
    "TextMessage",
    "Recipe",
    "PacketDecoder",
    "encode_packet",
    "encode_request_protocol_version",
    "decode_request_protocol_version",
    "encode_accepted",
    "decode_accepted",
    "encode_get_urcontrol_version",
    "encode_urcontrol_version",
    "decode_urcontrol_version",
    "encode_setup_outputs",
    "decode_setup_outputs",
    "encode_setup_inputs",
    "decode_setup_inputs",
    "encode_setup_reply",
    "decode_setup_reply",
    "answer_setup",
    "encode_start",
    "encode_pause",
    "encode_text_message",
    "decode_text_message",
    "encode_data_package",
    "decode_data_package",
]

HEADER = struct.Struct(">HB")
HEADER_SIZE = HEADER.size  # 3
MAX_PACKAGE_SIZE = 0xFFFF  # package_size is a uint16
PROTOCOL_VERSION = 2


class PackageType(IntEnum):
    """RTDE package types (RTDE guide; ur_rtde ``RTDECommand``; URCL ``PackageType``)."""

    REQUEST_PROTOCOL_VERSION = 86  # 'V'
    GET_URCONTROL_VERSION = 118  # 'v'
    TEXT_MESSAGE = 77  # 'M'
    DATA_PACKAGE = 85  # 'U'
    CONTROL_PACKAGE_SETUP_OUTPUTS = 79  # 'O'
    CONTROL_PACKAGE_SETUP_INPUTS = 73  # 'I'
    CONTROL_PACKAGE_START = 83  # 'S'
    CONTROL_PACKAGE_PAUSE = 80  # 'P'


class MessageLevel(IntEnum):
    """Warning levels of a v2 text message."""

    EXCEPTION = 0
    ERROR = 1
    WARNING = 2
    INFO = 3


#: RTDE type name -> struct format (big-endian added by the user).
TYPE_FORMATS: dict[str, str] = {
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
#: RTDE type name -> size in bytes on the wire.
TYPE_SIZES: dict[str, int] = {k: struct.calcsize(">" + v) for k, v in TYPE_FORMATS.items()}
_VECTOR_LEN: dict[str, int] = {"VECTOR3D": 3, "VECTOR6D": 6, "VECTOR6INT32": 6, "VECTOR6UINT32": 6}

NOT_FOUND = "NOT_FOUND"
IN_USE = "IN_USE"


def _registers(prefix: str, type_name: str, lo: int, hi: int) -> dict[str, str]:
    return {f"{prefix}{i}": type_name for i in range(lo, hi + 1)}


#: Every output field a UR controller exposes (RTDE guide; URCL ``g_type_list``) and every name
#: ur_rtde 1.6.5's receive interface may request. Input registers are readable as outputs too
#: (RTDE guide output table).
OUTPUT_FIELDS: dict[str, str] = {
    "timestamp": "DOUBLE",
    "target_q": "VECTOR6D",
    "target_qd": "VECTOR6D",
    "target_qdd": "VECTOR6D",
    "target_current": "VECTOR6D",
    "target_moment": "VECTOR6D",
    "actual_q": "VECTOR6D",
    "actual_qd": "VECTOR6D",
    "actual_qdd": "VECTOR6D",  # ur_rtde 1.6.5 state table; type inferred (see module docstring)
    "actual_current": "VECTOR6D",
    "actual_current_window": "VECTOR6D",
    "actual_current_as_torque": "VECTOR6D",  # ur_rtde 1.6.5 state table; type inferred
    "actual_moment": "VECTOR6D",  # ur_rtde 1.6.5 state table; type inferred
    "joint_control_output": "VECTOR6D",
    "actual_TCP_pose": "VECTOR6D",
    "actual_TCP_speed": "VECTOR6D",
    "actual_TCP_force": "VECTOR6D",
    "target_TCP_pose": "VECTOR6D",
    "target_TCP_speed": "VECTOR6D",
    "actual_digital_input_bits": "UINT64",
    "joint_temperatures": "VECTOR6D",
    "actual_execution_time": "DOUBLE",
    "robot_mode": "INT32",
    "joint_mode": "VECTOR6INT32",
    "safety_mode": "INT32",
    "safety_status": "INT32",
    "actual_tool_accelerometer": "VECTOR3D",
    "speed_scaling": "DOUBLE",
    "target_speed_fraction": "DOUBLE",
    "actual_momentum": "DOUBLE",
    "actual_main_voltage": "DOUBLE",
    "actual_robot_voltage": "DOUBLE",
    "actual_robot_current": "DOUBLE",
    "actual_joint_voltage": "VECTOR6D",
    "actual_digital_output_bits": "UINT64",
    "runtime_state": "UINT32",
    "elbow_position": "VECTOR3D",
    "elbow_velocity": "VECTOR3D",
    "robot_status_bits": "UINT32",
    "safety_status_bits": "UINT32",
    "analog_io_types": "UINT32",
    "standard_analog_input0": "DOUBLE",
    "standard_analog_input1": "DOUBLE",
    "standard_analog_output0": "DOUBLE",
    "standard_analog_output1": "DOUBLE",
    "io_current": "DOUBLE",
    "euromap67_input_bits": "UINT32",
    "euromap67_output_bits": "UINT32",
    "euromap67_24V_voltage": "DOUBLE",
    "euromap67_24V_current": "DOUBLE",
    "tool_mode": "UINT32",
    "tool_analog_input_types": "UINT32",
    "tool_analog_input0": "DOUBLE",
    "tool_analog_input1": "DOUBLE",
    "tool_output_voltage": "INT32",
    "tool_output_current": "DOUBLE",
    "tool_temperature": "DOUBLE",
    "tool_output_mode": "UINT8",  # this and the next two: 5.2.0 (RTDE guide outputs table)
    "tool_digital_output0_mode": "UINT8",
    "tool_digital_output1_mode": "UINT8",
    "tcp_force_scalar": "DOUBLE",
    "output_bit_registers0_to_31": "UINT32",
    "output_bit_registers32_to_63": "UINT32",
    **_registers("output_bit_register_", "BOOL", 64, 127),
    **_registers("output_int_register_", "INT32", 0, 47),
    **_registers("output_double_register_", "DOUBLE", 0, 47),
    "input_bit_registers0_to_31": "UINT32",
    "input_bit_registers32_to_63": "UINT32",
    **_registers("input_bit_register_", "BOOL", 64, 127),
    **_registers("input_int_register_", "INT32", 0, 47),
    **_registers("input_double_register_", "DOUBLE", 0, 47),
    "payload": "DOUBLE",
    "payload_cog": "VECTOR3D",
    "payload_inertia": "VECTOR6D",
    "script_control_line": "UINT32",
    "ft_raw_wrench": "VECTOR6D",  # e-Series 5.9+; units unconfirmed
    "joint_position_deviation_ratio": "DOUBLE",
    "collision_detection_ratio": "DOUBLE",
    "time_scale_source": "INT32",
    "tcp_offset": "VECTOR6D",
}

#: Every input field a client may set (RTDE guide inputs table; URCL ``g_type_list``), which covers the
#: registers and I/O names of ur_rtde 1.6.5's control and I/O interfaces (lower range 0..23 and, with
#: ``use_upper_range_registers``, upper range 24..47).
INPUT_FIELDS: dict[str, str] = {
    "speed_slider_mask": "UINT32",
    "speed_slider_fraction": "DOUBLE",
    "standard_digital_output_mask": "UINT8",
    "standard_digital_output": "UINT8",
    "configurable_digital_output_mask": "UINT8",
    "configurable_digital_output": "UINT8",
    "tool_digital_output_mask": "UINT8",
    "tool_digital_output": "UINT8",
    "tool_output_mode": "UINT8",
    "tool_digital_output0_mode": "UINT8",
    "tool_digital_output1_mode": "UINT8",
    "standard_analog_output_mask": "UINT8",
    "standard_analog_output_type": "UINT8",
    "standard_analog_output_0": "DOUBLE",
    "standard_analog_output_1": "DOUBLE",
    "input_bit_registers0_to_31": "UINT32",
    "input_bit_registers32_to_63": "UINT32",
    **_registers("input_bit_register_", "BOOL", 64, 127),
    **_registers("input_int_register_", "INT32", 0, 47),
    **_registers("input_double_register_", "DOUBLE", 0, 47),
    "external_force_torque": "VECTOR6D",
}


class Packet(NamedTuple):
    """One RTDE package: its type byte and its payload (header removed)."""

    type: int
    payload: bytes


class TextMessage(NamedTuple):
    """A protocol-v2 text message ``'M'``."""

    message: str
    source: str
    level: int


# --------------------------------------------------------------------------------------------
# Framing
# --------------------------------------------------------------------------------------------
def encode_packet(ptype: int, payload: bytes = b"") -> bytes:
    """Frame a payload: ``uint16 size`` (header included) + ``uint8 type`` + payload."""
    size = HEADER_SIZE + len(payload)
    if size > MAX_PACKAGE_SIZE:
        raise ValueError(
            f"RTDE package of {size} bytes exceeds the uint16 size field ({MAX_PACKAGE_SIZE}); "
            "send fewer fields"
        )
    if not 0 <= int(ptype) <= 255:
        raise ValueError(f"RTDE package type {ptype} is not a byte (0..255)")
    return HEADER.pack(size, int(ptype)) + bytes(payload)


def _need(payload: bytes, n: int, what: str) -> None:
    if len(payload) != n:
        raise ValueError(f"RTDE {what}: payload must be {n} bytes, got {len(payload)}")


# --------------------------------------------------------------------------------------------
# 'V', 'v', 'S', 'P'
# --------------------------------------------------------------------------------------------
def encode_request_protocol_version(version: int = PROTOCOL_VERSION) -> bytes:
    """Client request 'V': ``uint16 protocol_version`` (ur_rtde sends ``00 02``)."""
    if not 0 <= version <= 0xFFFF:
        raise ValueError(f"RTDE protocol version {version} does not fit a uint16")
    return encode_packet(PackageType.REQUEST_PROTOCOL_VERSION, struct.pack(">H", version))


def decode_request_protocol_version(payload: bytes) -> int:
    _need(payload, 2, "request protocol version")
    return struct.unpack(">H", payload)[0]


def encode_accepted(ptype: int, accepted: bool) -> bytes:
    """Controller reply to 'V', 'S' or 'P': ``uint8 accepted`` (1 or 0)."""
    if int(ptype) not in (
        PackageType.REQUEST_PROTOCOL_VERSION,
        PackageType.CONTROL_PACKAGE_START,
        PackageType.CONTROL_PACKAGE_PAUSE,
    ):
        raise ValueError(f"an 'accepted' reply exists only for 'V', 'S' and 'P', not type {ptype}")
    return encode_packet(ptype, b"\x01" if accepted else b"\x00")


def decode_accepted(payload: bytes) -> bool:
    _need(payload, 1, "accepted reply")
    return payload[0] != 0


def encode_get_urcontrol_version() -> bytes:
    """Client request 'v' (no payload)."""
    return encode_packet(PackageType.GET_URCONTROL_VERSION)


def encode_urcontrol_version(major: int, minor: int, bugfix: int, build: int) -> bytes:
    """Controller reply 'v': four ``uint32`` (major, minor, bugfix, build)."""
    try:
        return encode_packet(
            PackageType.GET_URCONTROL_VERSION, struct.pack(">4I", major, minor, bugfix, build)
        )
    except struct.error as exc:
        raise ValueError(f"URControl version parts must be uint32: {exc}") from None


def decode_urcontrol_version(payload: bytes) -> tuple[int, int, int, int]:
    _need(payload, 16, "URControl version reply")
    return struct.unpack(">4I", payload)


def encode_start() -> bytes:
    """Client request 'S' (no payload)."""
    return encode_packet(PackageType.CONTROL_PACKAGE_START)


def encode_pause() -> bytes:
    """Client request 'P' (no payload)."""
    return encode_packet(PackageType.CONTROL_PACKAGE_PAUSE)


# --------------------------------------------------------------------------------------------
# Setup ('O', 'I')
# --------------------------------------------------------------------------------------------
def _join_names(names: Iterable[str], trailing_comma: bool) -> bytes:
    names = list(names)
    for n in names:
        if not n or "," in n or not n.isascii():
            raise ValueError(f"RTDE field name {n!r} must be a non-empty ASCII name without commas")
    text = ",".join(names) + ("," if trailing_comma and names else "")
    return text.encode("ascii")


def _split_names(data: bytes) -> list[str]:
    text = data.decode("ascii", errors="replace")
    if text == "":
        return []
    items = text.split(",")
    if items[-1] == "":  # ur_rtde's trailing comma
        items.pop()
    return items


def encode_setup_outputs(names: Sequence[str], frequency: float, trailing_comma: bool = False) -> bytes:
    """Client request 'O' (v2): ``double output_frequency`` + comma-separated names.

    ``trailing_comma=True`` reproduces ur_rtde's request; UR's Python client sends none.
    """
    if not (math.isfinite(frequency) and frequency > 0):
        raise ValueError(f"RTDE output frequency must be a positive finite number of Hz, got {frequency}")
    return encode_packet(
        PackageType.CONTROL_PACKAGE_SETUP_OUTPUTS,
        struct.pack(">d", frequency) + _join_names(names, trailing_comma),
    )


def decode_setup_outputs(payload: bytes) -> tuple[float, list[str]]:
    """Parse a client 'O' request (v2) into (frequency, names); an empty last item is ignored."""
    if len(payload) < 8:
        raise ValueError(f"RTDE setup-outputs request: need at least 8 bytes (frequency), got {len(payload)}")
    return struct.unpack(">d", payload[:8])[0], _split_names(payload[8:])


def encode_setup_inputs(names: Sequence[str], trailing_comma: bool = False) -> bytes:
    """Client request 'I': comma-separated input names."""
    return encode_packet(PackageType.CONTROL_PACKAGE_SETUP_INPUTS, _join_names(names, trailing_comma))


def decode_setup_inputs(payload: bytes) -> list[str]:
    return _split_names(payload)


def encode_setup_reply(ptype: int, recipe_id: int, types: Sequence[str]) -> bytes:
    """Controller reply to 'O' or 'I': ``uint8 recipe_id`` + comma-separated type names.

    No trailing comma, as a controller sends it.
    """
    if int(ptype) not in (
        PackageType.CONTROL_PACKAGE_SETUP_OUTPUTS,
        PackageType.CONTROL_PACKAGE_SETUP_INPUTS,
    ):
        raise ValueError(f"a setup reply is type 'O' or 'I', not {ptype}")
    if not 0 <= recipe_id <= 255:
        raise ValueError(f"recipe id {recipe_id} must be 0..255")
    return encode_packet(ptype, bytes([recipe_id]) + ",".join(types).encode("ascii"))


def decode_setup_reply(payload: bytes) -> tuple[int, list[str]]:
    """Parse a setup reply into (recipe_id, type names)."""
    if len(payload) < 1:
        raise ValueError("RTDE setup reply: empty payload (expected a recipe id byte)")
    return payload[0], _split_names(payload[1:])


def answer_setup(
    names: Sequence[str], table: Mapping[str, str], recipe_id: int, in_use: Iterable[str] = ()
) -> tuple[int, list[str]]:
    """What a controller answers to a setup request: (recipe id, type per name).

    Unknown names get ``NOT_FOUND``, names in ``in_use`` get ``IN_USE``; either makes the recipe invalid and
    the returned id 0 (URCL tests ``parse_not_accepted_setup_output_protocolv2`` / ``..._inputs``).
    """
    busy = set(in_use)
    types = [IN_USE if n in busy else table.get(n, NOT_FOUND) for n in names]
    ok = bool(names) and all(t in TYPE_FORMATS for t in types)
    return (recipe_id if ok else 0), types


# --------------------------------------------------------------------------------------------
# Text messages ('M', v2)
# --------------------------------------------------------------------------------------------
def encode_text_message(message: str, source: str = "", level: int = MessageLevel.INFO) -> bytes:
    """v2 'M': ``uint8 len, message, uint8 len, source, uint8 warning_level``."""
    m = message.encode("utf-8")
    s = source.encode("utf-8")
    if len(m) > 255 or len(s) > 255:
        raise ValueError("RTDE text message and source must each be at most 255 bytes")
    if not 0 <= level <= 255:
        raise ValueError(f"warning level {level} must be 0..255 (EXCEPTION=0 .. INFO=3)")
    return encode_packet(PackageType.TEXT_MESSAGE, bytes([len(m)]) + m + bytes([len(s)]) + s + bytes([level]))


def decode_text_message(payload: bytes) -> TextMessage:
    try:
        n = payload[0]
        m = payload[1 : 1 + n]
        k = payload[1 + n]
        s = payload[2 + n : 2 + n + k]
        level = payload[2 + n + k]
    except IndexError:
        raise ValueError(f"RTDE text message truncated ({len(payload)} bytes)") from None
    if len(payload) != 3 + n + k:
        raise ValueError(f"RTDE text message: lengths say {3 + n + k} bytes, payload has {len(payload)}")
    return TextMessage(m.decode("utf-8", "replace"), s.decode("utf-8", "replace"), level)


# --------------------------------------------------------------------------------------------
# Recipes and data packages ('U')
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Recipe:
    """An agreed recipe: its id, the field names and their types, in wire order."""

    recipe_id: int
    names: tuple[str, ...]
    types: tuple[str, ...]
    _struct: struct.Struct = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "types", tuple(self.types))
        if not 1 <= self.recipe_id <= 255:
            raise ValueError(f"recipe id {self.recipe_id} must be 1..255 (0 means the setup was refused)")
        if len(self.names) != len(self.types):
            raise ValueError(f"recipe has {len(self.names)} names but {len(self.types)} types")
        if not self.names:
            raise ValueError("a recipe needs at least one field")
        bad = [f"{n}={t}" for n, t in zip(self.names, self.types, strict=True) if t not in TYPE_FORMATS]
        if bad:
            raise ValueError(
                f"recipe is not usable: {', '.join(bad)} (NOT_FOUND = unknown name, "
                "IN_USE = register owned by another client or a fieldbus)"
            )
        fmt = ">B" + "".join(TYPE_FORMATS[t] for t in self.types)
        object.__setattr__(self, "_struct", struct.Struct(fmt))

    @classmethod
    def from_names(cls, recipe_id: int, names: Sequence[str], table: Mapping[str, str]) -> Recipe:
        """Build a recipe by looking the names up in a field table (unknown names raise ValueError)."""
        return cls(recipe_id, tuple(names), tuple(table.get(n, NOT_FOUND) for n in names))

    @property
    def payload_size(self) -> int:
        """Bytes of a 'U' payload for this recipe (recipe id included)."""
        return self._struct.size

    def encode(self, values: Mapping[str, Any] | Sequence[Any]) -> bytes:
        """A complete 'U' package. ``values``: a mapping by name or a sequence in recipe order."""
        if isinstance(values, Mapping):
            missing = [n for n in self.names if n not in values]
            if missing:
                raise ValueError(f"data package for recipe {self.recipe_id} is missing {', '.join(missing)}")
            seq = [values[n] for n in self.names]
        else:
            seq = list(values)
            if len(seq) != len(self.names):
                raise ValueError(
                    f"recipe {self.recipe_id} has {len(self.names)} fields, got {len(seq)} values"
                )
        flat: list[Any] = [self.recipe_id]
        for name, typ, v in zip(self.names, self.types, seq, strict=True):
            n = _VECTOR_LEN.get(typ)
            if n is None:
                flat.append(v)
            else:
                vv = list(v)
                if len(vv) != n:
                    raise ValueError(f"{name} is {typ}: needs {n} values, got {len(vv)}")
                flat.extend(vv)
        try:
            payload = self._struct.pack(*flat)
        except struct.error as exc:
            raise ValueError(
                f"data package for recipe {self.recipe_id}: a value does not fit its type: {exc}"
            ) from None
        return encode_packet(PackageType.DATA_PACKAGE, payload)

    def decode(self, payload: bytes) -> dict[str, Any]:
        """Values of a 'U' payload (header removed) by name; vectors as tuples."""
        if len(payload) != self._struct.size:
            raise ValueError(
                f"data package for recipe {self.recipe_id}: expected {self._struct.size} bytes, "
                f"got {len(payload)}"
            )
        if payload[0] != self.recipe_id:
            raise ValueError(f"data package has recipe id {payload[0]}, expected {self.recipe_id}")
        flat = self._struct.unpack(payload)
        out: dict[str, Any] = {}
        i = 1
        for name, typ in zip(self.names, self.types, strict=True):
            n = _VECTOR_LEN.get(typ)
            if n is None:
                out[name] = flat[i]
                i += 1
            else:
                out[name] = tuple(flat[i : i + n])
                i += n
        return out


def encode_data_package(recipe: Recipe, values: Mapping[str, Any] | Sequence[Any]) -> bytes:
    return recipe.encode(values)


def decode_data_package(recipes: Mapping[int, Recipe] | Recipe, payload: bytes) -> tuple[int, dict[str, Any]]:
    """Decode a 'U' payload with the recipe its id names; returns (recipe_id, values)."""
    if not payload:
        raise ValueError("empty RTDE data package (no recipe id)")
    rid = payload[0]
    if isinstance(recipes, Recipe):
        recipe = recipes
    else:
        recipe = recipes.get(rid)  # type: ignore[assignment]
        if recipe is None:
            raise ValueError(f"data package names recipe {rid}, which was never set up")
    return rid, recipe.decode(payload)


# --------------------------------------------------------------------------------------------
# Stream decoder
# --------------------------------------------------------------------------------------------
#: Smallest legal payload per package type; types with a fixed set of sizes list them (both directions).
_MIN_PAYLOAD: dict[int, int] = {
    PackageType.DATA_PACKAGE: 1,
    PackageType.CONTROL_PACKAGE_SETUP_OUTPUTS: 1,
    PackageType.CONTROL_PACKAGE_SETUP_INPUTS: 0,
    PackageType.TEXT_MESSAGE: 1,
}
_FIXED_PAYLOAD: dict[int, frozenset[int]] = {
    PackageType.REQUEST_PROTOCOL_VERSION: frozenset({1, 2}),  # reply uint8 / request uint16
    PackageType.GET_URCONTROL_VERSION: frozenset({0, 16}),  # request / reply 4 x uint32
    PackageType.CONTROL_PACKAGE_START: frozenset({0, 1}),
    PackageType.CONTROL_PACKAGE_PAUSE: frozenset({0, 1}),
}


class PacketDecoder(StreamDecoder[Packet]):
    """Incremental RTDE package splitter (either direction).

    A header is accepted when its type is one of the eight package types and its size is between 3 and
    ``max_size``; anything else is garbage, skipped one byte at a time (``bytes_discarded``). A header with a
    known type but a payload length impossible for that type ('V' 1|2, 'v' 0|16, 'S'/'P' 0|1, 'U' >= 1,
    'O' >= 1, 'M' >= 1; and, for a 'U' whose recipe was registered with :meth:`expect_recipe`, exactly the
    recipe's size) counts in ``frames_bad`` and is skipped one byte.

    Limits of exactness: RTDE has no sync marker and no checksum (it relies on TCP). Garbage that happens to
    form a plausible header swallows up to ``size`` following bytes, and a truncated package swallows the
    start of the next one; neither can be detected. Lowering ``max_size`` (ur_rtde's largest package is well
    under 4 kB) narrows the first case.
    """

    def __init__(self, max_size: int = MAX_PACKAGE_SIZE) -> None:
        super().__init__()
        if not HEADER_SIZE <= max_size <= MAX_PACKAGE_SIZE:
            raise ValueError(f"max_size must be {HEADER_SIZE}..{MAX_PACKAGE_SIZE}, got {max_size}")
        self.max_size = max_size
        self._recipe_sizes: dict[int, int] = {}

    def expect_recipe(self, recipe: Recipe) -> None:
        """Check the length of 'U' packages carrying this recipe's id."""
        self._recipe_sizes[recipe.recipe_id] = recipe.payload_size

    def _scan(self, out: list[Packet]) -> int:
        buf = self._buf
        n = len(buf)
        pos = 0
        U = PackageType.DATA_PACKAGE
        while n - pos >= HEADER_SIZE:
            size = (buf[pos] << 8) | buf[pos + 1]
            ptype = buf[pos + 2]
            plen = size - HEADER_SIZE
            known = ptype in _FIXED_PAYLOAD or ptype in _MIN_PAYLOAD
            if not known or size < HEADER_SIZE or size > self.max_size:
                pos += 1
                self.bytes_discarded += 1
                continue
            fixed = _FIXED_PAYLOAD.get(ptype)
            bad = (plen not in fixed) if fixed is not None else (plen < _MIN_PAYLOAD[ptype])
            if not bad and ptype == U and self._recipe_sizes and plen >= 1:
                if n - pos < HEADER_SIZE + 1:
                    break  # need the recipe id to judge the size
                expected = self._recipe_sizes.get(buf[pos + 3])
                bad = expected is not None and plen != expected
            if bad:
                self.frames_bad += 1
                pos += 1
                self.bytes_discarded += 1
                continue
            if n - pos < size:
                break
            out.append(Packet(ptype, bytes(buf[pos + HEADER_SIZE : pos + size])))
            self.frames_ok += 1
            pos += size
        return pos
