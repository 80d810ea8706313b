"""Reading the log back: a linear MCAP reader that stops cleanly at the first incomplete record (a killed run)
and decodes each topic in one call (see :mod:`powersteer.record`)."""

from __future__ import annotations

import json
import struct
import zlib
from collections.abc import Iterator, Sequence
from operator import itemgetter
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import NonSeekingReader
from pydantic_core import from_json

from powersteer.record.codec import _U32, _CdrLayout
from powersteer.record.layout import _MESSAGE_FIXED, _METADATA_NAME


# ------------------------------------------------------------------------------------------------
# Reading
# ------------------------------------------------------------------------------------------------
class Table:
    """One topic's messages as columns: ``table.t`` (s) and ``table[field]`` (numpy arrays).

    Numbers become float (or int, bool) 1-D arrays of length ``len(table)``; fixed-length vectors
    become 2-D arrays ``(len(table), k)``; strings and lists of strings become object arrays.
    A field missing from some messages is NaN (numbers) or None there.
    """

    def __init__(self, topic: str, columns: dict[str, np.ndarray]) -> None:
        self.topic = topic
        self.columns = columns

    @property
    def t(self) -> np.ndarray:
        return self.columns["t"]

    @property
    def fields(self) -> list[str]:
        return [k for k in self.columns if k != "t"]

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise KeyError(f"{self.topic} has no field {name!r}; it has {self.fields}") from None

    def __contains__(self, name: object) -> bool:
        return name in self.columns

    def __len__(self) -> int:
        return int(self.columns["t"].shape[0])

    def __getattr__(self, name: str) -> np.ndarray:
        if name.startswith("_") or name in ("topic", "columns"):
            raise AttributeError(name)
        try:
            return self.columns[name]
        except KeyError:
            raise AttributeError(f"{self.topic} has no field {name!r}; it has {self.fields}") from None

    def window(self, t0: float, t1: float) -> Table:
        """The rows with ``t0 <= t <= t1``."""
        m = (self.t >= t0) & (self.t <= t1)
        return Table(self.topic, {k: v[m] for k, v in self.columns.items()})

    def __repr__(self) -> str:
        return f"Table({self.topic!r}, {len(self)} rows, fields={self.fields})"


class Log(dict):
    """``dict[topic, Table]`` plus ``.metadata`` (the Recorder's metadata, JSON values decoded) and
    ``.complete`` (False if the file ended early: a killed run) and ``.error`` (why it stopped)."""

    metadata: dict[str, Any]
    complete: bool
    error: str


def _column(values: list[Any]) -> np.ndarray:
    sample = next((v for v in values if v is not None), None)
    if isinstance(sample, bool):
        if all(isinstance(v, bool) for v in values):
            return np.array(values, dtype=bool)
        return np.array([np.nan if v is None else float(v) for v in values])
    if isinstance(sample, int) and all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return np.array(values, dtype=np.int64)
    if isinstance(sample, int | float):
        return np.array(values, dtype=float)  # numpy reads None (a null: non-finite) as NaN
    if isinstance(sample, list) and sample and all(isinstance(x, int | float) or x is None for x in sample):
        k = len(sample)
        try:  # every row a k-list (the usual case): one conversion, None as NaN
            arr = np.array(values, dtype=float)
            if arr.shape == (len(values), k):
                return arr
        except (TypeError, ValueError):  # rows missing or of other lengths
            pass
        if all(isinstance(v, list) and len(v) == k for v in values):
            try:
                return np.array(values, dtype=float)
            except (TypeError, ValueError):  # null (non-finite) entries
                return np.array([[np.nan if x is None else x for x in v] for v in values], dtype=float)
        nan = [np.nan] * k
        return np.array([v if isinstance(v, list) and len(v) == k else nan for v in values], dtype=float)
    out = np.empty(len(values), dtype=object)
    for i, v in enumerate(values):
        out[i] = v
    return out


# -- a linear MCAP reader (records per the MCAP spec, https://mcap.dev/spec): ~10x faster than mcap's
# StreamReader for these logs, and every topic's JSON is decoded in one call
_MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_METADATA = 0x02, 0x03, 0x04, 0x05, 0x06, 0x0C
_RECORD_HEAD = struct.Struct("<BQ")     # opcode, record length
_CHUNK_HEAD = struct.Struct("<QQQI")    # message start/end time, uncompressed size, uncompressed CRC32
_U16, _U64 = struct.Struct("<H"), struct.Struct("<Q")


class _Stop(Exception):
    """The file ends early or is damaged here: what was read so far is the log."""


def _string(buf: bytes, pos: int, stop: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > stop:
        raise _Stop("string runs past its record")
    return buf[pos + 4:end].decode(), end


def _string_map(buf: bytes, pos: int, stop: int) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    end = pos + n
    if end > stop:
        raise _Stop("map runs past its record")
    out = {}
    while pos < end:
        k, pos = _string(buf, pos, end)
        v, pos = _string(buf, pos, end)
        out[k] = v
    return out, end


def _decompress(compression: str, blob: bytes, size: int) -> bytes:
    if compression == "":
        return blob
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(blob, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(blob)
    raise _Stop(f"unsupported chunk compression {compression!r}")


def _records(buf: bytes, pos: int, end: int, channels: dict[int, list[bytes]], rows: dict[str, list[bytes]],
             log: Log, top: bool) -> bool:
    """Read the records in ``buf[pos:end]``: messages (their JSON bytes into ``rows[topic]``), channels,
    chunks (``top`` level only), the metadata. True once the footer and the closing magic were read."""
    head = _RECORD_HEAD.unpack_from
    u16 = _U16.unpack_from
    while pos < end:
        if pos + 9 > end:
            raise _Stop("the file ends inside a record header")
        op, length = head(buf, pos)
        start = pos + 9
        stop = start + length
        if stop > end:
            raise _Stop(f"the file ends inside a record (opcode 0x{op:02x}, {length} bytes)")
        if op == _OP_MESSAGE:
            sink = channels.get(u16(buf, start)[0])
            if sink is not None:
                sink.append(buf[start + _MESSAGE_FIXED:stop])
        elif op == _OP_CHUNK and top:
            _t0, _t1, size, crc = _CHUNK_HEAD.unpack_from(buf, start)
            compression, q = _string(buf, start + _CHUNK_HEAD.size, stop)
            (n,) = _U64.unpack_from(buf, q)
            q += 8
            if q + n > stop:
                raise _Stop("chunk data runs past its record")
            raw = _decompress(compression, buf[q:q + n], size)
            if len(raw) != size or (crc and zlib.crc32(raw) != crc):
                raise _Stop("chunk CRC or size mismatch")
            _records(raw, 0, len(raw), channels, rows, log, False)
        elif op == _OP_CHANNEL:
            (cid,) = u16(buf, start)
            (sid,) = u16(buf, start + 2)
            topic, q = _string(buf, start + 4, stop)
            encoding, _q = _string(buf, q, stop)
            if cid not in channels:
                channels[cid] = rows.setdefault(topic, [])
                log._encodings.setdefault(topic, (encoding, log._schemas.get(sid)))
        elif op == _OP_SCHEMA:
            (sid,) = u16(buf, start)
            name, q = _string(buf, start + 2, stop)
            senc, q = _string(buf, q, stop)
            (n,) = _U32.unpack_from(buf, q)
            if q + 4 + n > stop:
                raise _Stop("schema data runs past its record")
            log._schemas[sid] = (name, senc, buf[q + 4:q + 4 + n])
        elif op == _OP_METADATA and top:
            name, q = _string(buf, start, stop)
            if name == _METADATA_NAME:
                meta, _q = _string_map(buf, q, stop)
                log.metadata = {k: _maybe_json(v) for k, v in meta.items()}
        elif op == _OP_FOOTER and top:
            if buf[stop:stop + 8] != _MAGIC:
                raise _Stop("the file ends after the footer without the closing magic")
            return True
        pos = stop
    if top:
        raise _Stop("the file ends before the footer")
    return False


def read_log(path: str | Path) -> Log:
    """Read a log into ``{topic: Table}``, linearly, tolerating a truncated file (no footer).

    Messages are returned per topic in the order written, up to the last complete chunk.
    Raises ValueError if the file is missing or is not an MCAP file.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"read_log: no such file {p}")
    buf = p.read_bytes()
    if len(buf) < len(_MAGIC):
        raise ValueError(f"read_log: {p} is not an MCAP file or is empty ({len(buf)} bytes)")
    if buf[:8] != _MAGIC:
        raise ValueError(f"read_log: {p} is not an MCAP file (bad magic bytes)")
    rows: dict[str, list[bytes]] = {}
    log = Log()
    log.metadata = {}
    log.complete = False
    log.error = ""
    log._schemas, log._encodings = {}, {}
    try:
        log.complete = _records(buf, 8, len(buf), {}, rows, log, True)
    except _Stop as exc:
        log.error = str(exc)
    except Exception as exc:  # noqa: BLE001 - any failure past the header is the truncation point
        log.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    encodings = log.__dict__.pop("_encodings")
    del log._schemas
    for topic, blobs in rows.items():
        enc, schema = encodings.get(topic, ("json", None))
        if enc == "cdr":
            log[topic] = _cdr_table(topic, blobs, schema, log)
            continue
        try:
            msgs = from_json(b"[" + b",".join(blobs) + b"]", cache_strings="keys") if blobs else []
        except ValueError:  # a damaged message: decode one by one, keep the prefix before it
            msgs = []
            for b in blobs:
                try:
                    msgs.append(from_json(b))
                except ValueError as exc:
                    log.error = log.error or f"{topic}: undecodable message ({exc})"
                    break
        log[topic] = _table(topic, msgs)
    return log


def _cdr_layout(topic: str, schema: tuple[str, str, bytes] | None) -> _CdrLayout:
    if schema is None or schema[1] != "ros2msg":
        raise ValueError(f"{topic}: a CDR channel without a ros2msg schema")
    return _CdrLayout.from_msg_text(schema[2].decode())


def _cdr_table(topic: str, blobs: list[bytes], schema: tuple[str, str, bytes] | None, log: Log) -> Table:
    """A CDR topic's messages as columns; a damaged message ends the topic there (the prefix is kept)."""
    try:
        layout = _cdr_layout(topic, schema)
    except ValueError as exc:
        log.error = log.error or str(exc)
        return Table(topic, {"t": np.zeros(0)})
    if not blobs:
        return Table(topic, {"t": np.zeros(0), **{name: np.zeros(0) for name, _k, _n in layout.fields[1:]}})
    try:
        return Table(topic, layout.decode(blobs))
    except (ValueError, struct.error, UnicodeDecodeError) as exc:
        good = []
        for b in blobs:
            try:
                layout.decode([b])
            except (ValueError, struct.error, UnicodeDecodeError):
                break
            good.append(b)
        log.error = log.error or f"{topic}: undecodable message ({exc})"
        return Table(topic, layout.decode(good) if good else {"t": np.zeros(0)})


def _table(topic: str, msgs: list[dict[str, Any]]) -> Table:
    if not msgs:
        return Table(topic, {"t": np.zeros(0)})
    keys: dict[str, None] = {"t": None}
    first = msgs[0].keys()
    if all(m.keys() == first for m in msgs):  # one schema per topic: every message has every field
        keys.update(dict.fromkeys(first))
        return Table(topic, {k: _column(list(map(itemgetter(k), msgs))) for k in keys})
    for m in msgs:
        keys.update(dict.fromkeys(m))
    return Table(topic, {k: _column([m.get(k) for m in msgs]) for k in keys})


def _maybe_json(text: str) -> Any:
    try:
        return json.loads(text)
    except (ValueError, TypeError):
        return text


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The Recorder's metadata of a log (works on truncated files too)."""
    return read_log(path).metadata


def iter_messages(
    path: str | Path, topics: Sequence[str] | None = None
) -> Iterator[tuple[str, dict[str, Any]]]:
    """Yield ``(topic, message dict)`` in file order, stopping quietly at a truncation (for replay)."""
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, validate_crcs=True)
        it = reader.iter_messages(topics=topics, log_time_order=False)
        while True:
            try:
                schema, channel, message = next(it)
            except StopIteration:
                return
            except Exception:  # noqa: BLE001 - truncated tail
                return
            if channel.message_encoding == "cdr":
                cols = _cdr_layout(channel.topic, (schema.name, schema.encoding, schema.data)).decode([message.data])
                yield channel.topic, {k: (v[0].tolist() if hasattr(v[0], "tolist") else v[0]) for k, v in cols.items()}
            else:
                yield channel.topic, json.loads(message.data)
