"""Message encodings of the log: strict JSON with a JSON schema derived from the first payload, or ROS 2 CDR
with a ``ros2msg`` schema (``record.encoding``); one :class:`TopicCodec` per topic, for the log and for a live
publisher (see :mod:`powersteer.record`)."""

from __future__ import annotations

import json
import struct
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from pydantic_core import to_json


def _to_plain(obj: Any) -> Any:
    """JSON fallback for numpy values (arrays, scalars) that json cannot encode itself."""
    tolist = getattr(obj, "tolist", None)
    if tolist is not None:
        return tolist()
    raise TypeError(f"cannot record a value of type {type(obj).__name__}; use floats, ints, str or lists")


def _encode(msg: Mapping[str, Any]) -> bytes:
    """Compact strict JSON: shortest round-trip floats, non-finite floats as ``null``, numpy values via
    ``tolist``. pydantic-core's serializer (Rust) costs ~1 µs for a loop message, ~6x less than the
    standard library's C encoder (whose float repr dominates)."""
    return to_json(msg, inf_nan_mode="null", fallback=_to_plain)


def _plain(value: Any) -> Any:
    """A numpy array as a list (the serializer's fallback for arrays costs more than ``tolist``)."""
    return value.tolist() if isinstance(value, np.ndarray) else value


def _json_type(value: Any, where: str) -> dict[str, Any]:
    """The JSON schema of one payload value."""
    if isinstance(value, bool | np.bool_):
        return {"type": "boolean"}
    if isinstance(value, int | np.integer):
        return {"type": "integer"}
    if isinstance(value, float | np.floating):
        return {"type": "number"}
    if isinstance(value, str):
        return {"type": "string"}
    if isinstance(value, np.ndarray):
        if value.ndim != 1:
            raise ValueError(f"{where}: arrays must be 1-D (got shape {value.shape}); flatten it first")
        if value.dtype.kind == "b":
            item = {"type": "boolean"}
        elif value.dtype.kind in "iu":
            item = {"type": "integer"}
        elif value.dtype.kind == "f":
            item = {"type": "number"}
        else:
            raise ValueError(f"{where}: array dtype {value.dtype} is not numeric")
        return {"type": "array", "items": item, "minItems": value.size, "maxItems": value.size}
    if isinstance(value, list | tuple):
        if all(isinstance(v, str) for v in value):
            return {"type": "array", "items": {"type": "string"}}
        if all(
            isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool) for v in value
        ):
            kind = "integer" if all(isinstance(v, int | np.integer) for v in value) and value else "number"
            return {"type": "array", "items": {"type": kind}, "minItems": len(value), "maxItems": len(value)}
        raise ValueError(f"{where}: lists must hold only numbers or only strings")
    raise ValueError(
        f"{where}: cannot record a value of type {type(value).__name__}; use floats, ints, bools, str, "
        "lists of numbers or strings, or 1-D numpy arrays"
    )


def _schema_for(topic: str, payload: Mapping[str, Any]) -> dict[str, Any]:
    props: dict[str, Any] = {"t": {"type": "number", "description": "time, s"}}
    for key, value in payload.items():
        if not isinstance(key, str):
            raise ValueError(f"{topic}: payload keys must be strings (got {key!r})")
        if key == "t":
            raise ValueError(f"{topic}: 't' is reserved for the message time; rename that field")
        props[key] = _json_type(value, f"{topic}.{key}")
    return {"type": "object", "title": topic, "properties": props, "required": list(props)}


# ------------------------------------------------------------------------------------------------
# Message encodings: one codec per topic (JSON or ROS 2 CDR), for the log and for a live publisher
# ------------------------------------------------------------------------------------------------
#: CDR little-endian encapsulation header (ROS 2's rmw serialization, OMG DDS-XTypes 7.6.3.1.2)
_CDR_HEADER = b"\x00\x01\x00\x00"
_CDR_FMT = {"float64": ("d", 8), "float32": ("f", 4), "int64": ("q", 8), "bool": ("?", 1)}
_SEQUENCE = -1  # a field's count: an unbounded sequence (string[])
_U32 = struct.Struct("<I")   # a CDR string's length (and an MCAP string's)


class TopicCodec(NamedTuple):
    """How one topic's messages are encoded: what an MCAP channel (or a Foxglove WebSocket channel) announces and
    the function that turns one message into its bytes."""

    topic: str
    #: the channel's message encoding: ``"cdr"`` (ROS 2 CDR) or ``"json"``
    message_encoding: str
    #: the schema's name (``powersteer_msgs/msg/ControlCommand`` for CDR), encoding (``"ros2msg"`` or
    #: ``"jsonschema"``) and data (the ``.msg`` text or the JSON schema, UTF-8)
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    #: the payload's fields (without ``t``), in the schema's order after ``t``
    fields: tuple[str, ...]
    #: one message (the payload's fields plus ``"t"``, seconds) -> its bytes
    encode: Callable[[Mapping[str, Any]], bytes]


def _msg_type_name(topic: str) -> str:
    parts = [p for p in topic.replace("-", "_").split("/") if p]
    return "powersteer_msgs/msg/" + ("".join(w[:1].upper() + w[1:] for p in parts for w in p.split("_")) or "Message")


def _cdr_field(value: Any, where: str, float32: bool) -> tuple[str, int | None]:
    """The ROS 2 type of one payload value: (base type, count: None scalar, k fixed array, -1 sequence)."""
    vec = "float32" if float32 else "float64"
    if isinstance(value, bool | np.bool_):
        return "bool", None
    if isinstance(value, int | np.integer):
        return "int64", None
    if isinstance(value, float | np.floating):
        return "float64", None
    if isinstance(value, str):
        return "string", None
    if isinstance(value, np.ndarray):
        if value.ndim != 1:
            raise ValueError(f"{where}: arrays must be 1-D (got shape {value.shape}); flatten it first")
        kind = {"b": "bool", "i": "int64", "u": "int64", "f": vec}.get(value.dtype.kind)
        if kind is None:
            raise ValueError(f"{where}: array dtype {value.dtype} is not numeric")
        return kind, int(value.size)
    if isinstance(value, list | tuple):
        if all(isinstance(v, str) for v in value):
            return "string", _SEQUENCE
        if all(isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool) for v in value):
            ints = bool(value) and all(isinstance(v, int | np.integer) for v in value)
            return ("int64" if ints else vec), len(value)
        raise ValueError(f"{where}: lists must hold only numbers or only strings")
    raise ValueError(
        f"{where}: cannot record a value of type {type(value).__name__}; use floats, ints, bools, str, "
        "lists of numbers or strings, or 1-D numpy arrays"
    )


class _CdrLayout:
    """A CDR message layout: ``t`` (float64), the fixed-size fields, then the strings and string sequences.
    Fixed fields are aligned to their size relative to the end of the encapsulation header (CDR); the fixed part
    is one ``struct`` call."""

    def __init__(self, fields: Sequence[tuple[str, str, int | None]]) -> None:
        fixed = [f for f in fields if f[1] != "string"]
        tail = [f for f in fields if f[1] == "string"]
        self.fields = [("t", "float64", None), *fixed, *tail]
        fmt, off, self.dtype_fields = "<", 0, []
        for name, kind, n in [("t", "float64", None), *fixed]:
            code, size = _CDR_FMT[kind]
            pad = -off % size
            if pad:
                fmt += f"{pad}x"
                self.dtype_fields.append((f"_pad{off}", f"V{pad}"))
                off += pad
            k = 1 if n is None else n
            fmt += f"{k}{code}" if k != 1 else code
            np_code = {"d": "<f8", "f": "<f4", "q": "<i8", "?": "?"}[code]
            self.dtype_fields.append((name, np_code) if n is None else (name, np_code, (n,)))
            off += k * size
        self.struct = struct.Struct(fmt)
        self.fixed = [("t", "float64", None), *fixed]
        self.tail = tail
        self.fixed_size = off
        self.arrays = tuple(n is not None for _name, _k, n in self.fixed)

    def msg_text(self) -> str:
        lines = []
        for name, kind, n in self.fields:
            suffix = "" if n is None else ("[]" if n == _SEQUENCE else f"[{n}]")
            lines.append(f"{kind}{suffix} {name}")
        return "\n".join(lines) + "\n"

    @classmethod
    def from_msg_text(cls, text: str) -> _CdrLayout:
        fields = []
        for line in text.splitlines():
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            typ, name = line.split()
            n: int | None = None
            if typ.endswith("[]"):
                typ, n = typ[:-2], _SEQUENCE
            elif typ.endswith("]"):
                typ, k = typ[:-1].split("[")
                n = int(k)
            if typ not in _CDR_FMT and typ != "string":
                raise ValueError(f"unsupported ros2msg type {typ!r}")
            fields.append((name, typ, n))
        if not fields or fields[0] != ("t", "float64", None):
            raise ValueError("a powersteer CDR schema starts with 'float64 t'")
        return cls(fields[1:])

    def encoder(self) -> Callable[[Mapping[str, Any]], bytes]:
        """The encoder of one message dict: one ``struct`` call for the header and the fixed part (the fields in
        layout order, arrays spread), then the strings."""
        pack = struct.Struct("<4s" + self.struct.format.lstrip("<")).pack
        fields = tuple((name, n is not None) for name, _k, n in self.fixed)
        header = _CDR_HEADER

        def fixed(msg: Mapping[str, Any]) -> bytes:
            vals: list[Any] = [header]
            for name, spread in fields:
                if spread:
                    vals.extend(msg[name])
                else:
                    vals.append(msg[name])
            return pack(*vals)

        tail = tuple((name, n == _SEQUENCE) for name, _k, n in self.tail)
        if not tail:
            return fixed
        start = self.fixed_size
        cache: dict[tuple[str, ...], bytes] = {}

        def encode(msg: Mapping[str, Any]) -> bytes:
            out = [fixed(msg)]
            off = start
            for name, is_seq in tail:
                v = msg[name]
                if is_seq:
                    key = tuple(v)
                    blob = cache.get(key) if off == start else None
                    if blob is None:
                        blob = _cdr_strings(key, off)
                        if off == start and len(cache) < 256:
                            cache[key] = blob
                else:
                    blob = _cdr_string(str(v), off)
                out.append(blob)
                off += len(blob)
            return b"".join(out)

        return encode

    def decode(self, blobs: list[bytes]) -> dict[str, np.ndarray]:
        """Every message of a topic -> columns (as :func:`read_log` gives them for JSON)."""
        size = 4 + self.fixed_size
        dtype = np.dtype([("_header", "V4"), *self.dtype_fields])
        if self.tail:
            heads = b"".join(b[:size] for b in blobs)
        else:
            heads = b"".join(blobs)
        if len(heads) != size * len(blobs) or any(len(b) < size for b in blobs):
            raise ValueError("a CDR message is shorter than its schema's fixed part")
        rec = np.frombuffer(heads, dtype=dtype, count=len(blobs))
        cols: dict[str, np.ndarray] = {}
        for name, kind, _n in self.fixed:
            a = rec[name]
            if kind.startswith("float"):
                cols[name] = a.astype(np.float64)
            else:
                cols[name] = a.astype(np.int64 if kind == "int64" else bool)
        for name, _kind, _n in self.tail:
            cols[name] = np.empty(len(blobs), dtype=object)
        if self.tail:
            for i, b in enumerate(blobs):
                off = size
                for name, _kind, n in self.tail:
                    v, off = _cdr_read_strings(b, off) if n == _SEQUENCE else _cdr_read_string(b, off)
                    cols[name][i] = v
        return cols


def _cdr_string(text: str, off: int) -> bytes:
    """A CDR string at offset ``off`` (after the header): padding to 4, uint32 length with the NUL, bytes, NUL."""
    raw = text.encode()
    return b"\x00" * (-off % 4) + _U32.pack(len(raw) + 1) + raw + b"\x00"


def _cdr_strings(texts: Sequence[str], off: int) -> bytes:
    pad = -off % 4
    out = [b"\x00" * pad, _U32.pack(len(texts))]
    off += pad + 4
    for s in texts:
        b = _cdr_string(s, off)
        out.append(b)
        off += len(b)
    return b"".join(out)


def _cdr_read_string(buf: bytes, pos: int) -> tuple[str, int]:
    pos += -(pos - 4) % 4
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if n < 1 or end > len(buf):
        raise ValueError("a CDR string runs past its message")
    return buf[pos + 4:end - 1].decode(), end


def _cdr_read_strings(buf: bytes, pos: int) -> tuple[list[str], int]:
    pos += -(pos - 4) % 4
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    out = []
    for _ in range(n):
        s, pos = _cdr_read_string(buf, pos)
        out.append(s)
    return out, pos


def topic_codec(topic: str, payload: Mapping[str, Any], encoding: str = "cdr", float32: bool = True) -> TopicCodec:
    """THE codec of a topic, for the log and for any live publisher of the same topics: its message encoding,
    its schema (name, encoding, data) and the encoder of one message.

    ``payload``: a sample message's fields (without ``t``; their types fix the schema: floats, ints, bools, str,
    lists of numbers or strings, 1-D numpy arrays). ``encoding``: ``"cdr"`` (ROS 2 CDR, schema ``ros2msg``: the
    fields as ``float64 t`` then the fixed-size fields in the payload's order, then strings and ``string[]``;
    vectors of floats as ``float32[k]`` when ``float32``, scalars and ``t`` float64) or ``"json"`` (the JSON
    messages and JSON schema the log has always had). Foxglove and the mcap tools read both natively. The encoder
    takes the payload's fields plus ``"t"`` (s) and returns the message's bytes."""
    if not isinstance(topic, str) or not topic:
        raise ValueError(f"recorder: topic must be a non-empty string (got {topic!r})")
    for key in payload:
        if not isinstance(key, str):
            raise ValueError(f"{topic}: payload keys must be strings (got {key!r})")
        if key == "t":
            raise ValueError(f"{topic}: 't' is reserved for the message time; rename that field")
    if encoding == "json":
        schema = _schema_for(topic, payload)
        return TopicCodec(topic, "json", topic.strip("/").replace("/", ".") or topic, "jsonschema",
                          json.dumps(schema).encode(), tuple(payload), _encode)
    if encoding != "cdr":
        raise ValueError(f"recorder: encoding {encoding!r} must be 'cdr' or 'json' (record.encoding)")
    fields = [(k, *_cdr_field(v, f"{topic}.{k}", float32)) for k, v in payload.items()]
    layout = _CdrLayout(fields)
    return TopicCodec(topic, "cdr", _msg_type_name(topic), "ros2msg", layout.msg_text().encode(),
                      tuple(name for name, _k, _n in layout.fields[1:]), layout.encoder())
