"""Writing the log: :class:`Recorder` appends each message to the open MCAP chunk directly (see
:mod:`powersteer.record`)."""

from __future__ import annotations

import json
import struct
import threading
from collections.abc import Callable, Mapping
from itertools import chain
from pathlib import Path
from typing import Any

from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, IndexType, Writer

from powersteer.core.types import Command, ProbeSample, RobotState, WrenchSample
from powersteer.devices.params import RecordParams
from powersteer.record.codec import _plain, _to_plain, topic_codec
from powersteer.record.layout import (
    _MESSAGE_FIXED,
    _MESSAGE_HEAD,
    _MESSAGE_OP,
    _METADATA_NAME,
    _PROFILE,
    TOPIC_COMMAND,
    TOPIC_EVENTS,
    TOPIC_PROBE_RAW,
    TOPIC_ROBOT_STATE,
    TOPIC_TRUTH,
    TOPIC_WRIST_RAW,
)

_NAN6 = [float("nan")] * 6   # joint speeds of a state that has positions only
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}




class _PackedMessageIndex(MessageIndex):
    """A chunk's message index that packs its (log time, offset) pairs in one call when the writer
    finishes the chunk (``MessageIndex.write`` packs two integers per message one by one); same bytes."""

    def write(self, stream: Any) -> None:
        n = len(self.records)
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(n * 16)
        stream.write(struct.pack(f"<{2 * n}Q", *chain.from_iterable(self.records)))
        stream.finish_record()


class _ChunkAppender:
    """Appends Message records to the mcap ``Writer``'s open chunk directly (~1 µs instead of ~5 µs
    for ``Writer.add_message``, which builds a record object and packs five fields one by one).

    It keeps exactly the bookkeeping ``add_message`` does (file statistics, the chunk's time range and
    message index) and lets the writer finish chunks, so the file is byte-identical; it is used only
    when the writer has the layout of the mcap release it was written against (mcap 1.x), otherwise
    the Recorder calls ``add_message``.
    """

    __slots__ = ("_cb", "_stats", "_chunk_size", "_finalize", "_index")

    def __init__(self, writer: Writer, index: bool = True) -> None:
        #: keep the chunk's message index (False: the writer does not write message indexes)
        self._index = index
        self._cb = writer._Writer__chunk_builder  # type: ignore[attr-defined]
        self._stats = writer._Writer__statistics  # type: ignore[attr-defined]
        self._chunk_size = int(writer._Writer__chunk_size)  # type: ignore[attr-defined]
        self._finalize = writer._Writer__finalize_chunk  # type: ignore[attr-defined]
        cb, st = self._cb, self._stats
        for obj, names in ((cb, ("message_indices", "num_messages", "message_start_time", "message_end_time")),
                           (st, ("message_count", "message_start_time", "message_end_time",
                                 "channel_message_counts"))):
            for name in names:
                if not hasattr(obj, name):
                    raise AttributeError(name)
        if not (hasattr(cb.record_writer, "_buffer") and hasattr(cb.record_writer._buffer, "tell")):
            raise AttributeError("record_writer._buffer")

    @classmethod
    def for_writer(cls, writer: Writer, index: bool = True) -> _ChunkAppender | None:
        try:
            return cls(writer, index)
        except AttributeError:  # another mcap layout: use the public add_message
            return None

    def add(self, channel_id: int, ns: int, data: bytes, sequence: int) -> None:
        st, cb = self._stats, self._cb
        # the file's statistics, as Writer.add_message keeps them
        if st.message_count == 0:
            st.message_start_time = ns
        elif ns < st.message_start_time:
            st.message_start_time = ns
        if ns > st.message_end_time:
            st.message_end_time = ns
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        # the chunk's time range and message index, as ChunkBuilder.add_message keeps them
        if cb.num_messages == 0:
            cb.message_start_time = ns
        elif ns < cb.message_start_time:
            cb.message_start_time = ns
        if ns > cb.message_end_time:
            cb.message_end_time = ns
        buf = cb.record_writer._buffer  # replaced by a new buffer whenever a chunk is finished
        if self._index:
            index = cb.message_indices.get(channel_id)
            if index is None:
                index = cb.message_indices[channel_id] = _PackedMessageIndex(channel_id=channel_id, records=[])
            index.records.append((ns, buf.tell()))
        cb.num_messages += 1
        buf.write(_MESSAGE_HEAD.pack(_MESSAGE_OP, _MESSAGE_FIXED + len(data), channel_id, sequence, ns, ns))
        buf.write(data)
        if buf.tell() > self._chunk_size:
            self._finalize()


class Recorder:
    """Write an MCAP log: ``Recorder(path, metadata)``, then ``write(topic, t, payload)``, ``close()``.

    ``metadata`` (str -> anything; non-strings are stored as JSON) goes into the file's metadata
    record ``powersteer``. A topic is registered on first use with a JSON schema derived from that
    first payload; later payloads on the topic must have the same keys. A context manager.
    Thread-safe (one lock), though the loop is expected to be the only writer.
    """

    def __init__(
        self, path: str | Path, metadata: Mapping[str, Any] | None = None, config: RecordParams | None = None
    ) -> None:
        cfg = config if config is not None else RecordParams()
        self.path = Path(path)
        if not self.path.parent.is_dir():
            raise ValueError(f"recorder: directory {self.path.parent} does not exist; create it first")
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(
            self._file,
            chunk_size=cfg.chunk_size_bytes,
            compression=_COMPRESSION[cfg.compression],
            index_types=IndexType.ALL if cfg.message_index else IndexType.ALL & ~IndexType.MESSAGE,
        )
        self._writer.start(profile=_PROFILE, library="powersteer")
        meta = {
            str(k): (v if isinstance(v, str) else json.dumps(v, default=_to_plain))
            for k, v in (metadata or {}).items()
        }
        self._writer.add_metadata(_METADATA_NAME, meta)
        appender = (_ChunkAppender.for_writer(self._writer) if cfg.message_index
                    else _ChunkAppender.for_writer(self._writer, False))
        self._add_message = appender.add if appender is not None else self._public_add
        self._flush_interval_ns = int(cfg.flush_interval_s * 1e9)
        self._next_flush_ns: int | None = None
        self._channels: dict[str, tuple[int, frozenset[str], Callable[[Mapping[str, Any]], bytes]]] = {}
        self._encoding = cfg.encoding
        self._float32 = cfg.cdr_float32
        self._truth_every = cfg.truth_every
        self._joints = cfg.robot_joints
        self._truth_calls = 0
        self._seq: dict[int, int] = {}
        self._lock = threading.Lock()
        self._closed = False
        self.messages_written = 0
        self._file.flush()

    def _public_add(self, channel_id: int, ns: int, data: bytes, sequence: int) -> None:
        self._writer.add_message(channel_id, ns, data, ns, sequence)

    # -- the general path ---------------------------------------------------------------------
    def write(self, topic: str, t: float, payload: Mapping[str, Any]) -> None:
        """Record ``payload`` (floats, ints, bools, str, lists, 1-D numpy arrays) on ``topic`` at ``t`` s."""
        msg = dict(payload)
        msg["t"] = t
        self._put(topic, t, msg, payload, True)

    def _put(self, topic: str, t: float, msg: dict[str, Any], payload: Mapping[str, Any] | None,
             check: bool) -> None:
        """Write ``msg`` (the payload plus ``"t"``, last). ``payload`` (or ``msg`` less ``t``) gives the
        schema on first use; ``check``: compare ``payload``'s fields with the topic's (the loop's fixed
        topics skip it)."""
        if not (t >= 0.0 and t < 1.8e10):  # also rejects NaN; 1.8e10 s is the uint64 ns limit
            raise ValueError(f"recorder: {topic}: time t={t!r} must be finite and >= 0 seconds")
        msg["t"] = t = float(t)
        with self._lock:
            if self._closed:
                raise ValueError(f"recorder: {self.path} is closed; open a new Recorder to write")
            entry = self._channels.get(topic)
            if entry is None:
                if payload is None:
                    payload = {k: v for k, v in msg.items() if k != "t"}
                entry = self._register(topic, payload)
            elif check and entry[1] != payload.keys():
                raise ValueError(
                    f"recorder: {topic}: fields {sorted(payload)} differ from the first message's "
                    f"{sorted(entry[1])}; a topic keeps one schema"
                )
            cid = entry[0]
            try:
                data = entry[2](msg)
            except (ValueError, TypeError, KeyError, struct.error) as exc:  # a value the topic's codec cannot write
                raise ValueError(f"recorder: {topic}: {exc} (a topic keeps the types of its first message)") from None
            ns = int(t * 1e9)
            seq = self._seq[cid]
            self._seq[cid] = seq + 1
            self._add_message(cid, ns, data, seq)
            self.messages_written += 1
            nxt = self._next_flush_ns
            if nxt is None:
                self._next_flush_ns = ns + self._flush_interval_ns
            elif ns >= nxt:
                self._writer.flush()
                self._next_flush_ns = ns + self._flush_interval_ns

    def _register(self, topic: str, payload: Mapping[str, Any]) -> tuple[int, frozenset[str], Any]:
        codec = topic_codec(topic, payload, self._encoding, self._float32)
        sid = self._writer.register_schema(codec.schema_name, codec.schema_encoding, codec.schema_data)
        cid = self._writer.register_channel(topic, codec.message_encoding, sid)
        entry = (cid, frozenset(payload.keys()), codec.encode)
        self._channels[topic] = entry
        self._seq[cid] = 0
        return entry

    def flush(self) -> None:
        """Write the open chunk and flush the file now."""
        with self._lock:
            if not self._closed:
                self._writer.flush()

    def close(self) -> None:
        """Finish the file (summary, footer) and close it. Safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the loop's topics --------------------------------------------------------------------
    def wrist_raw(self, sample: WrenchSample) -> None:
        """``/wrist/raw`` at the sample's arrival time."""
        self._put(TOPIC_WRIST_RAW, sample.t,
                  {"wrench_sensor": _plain(sample.wrench_sensor), "seq": int(sample.seq), "t": 0.0}, None, False)

    def probe_raw(self, sample: ProbeSample) -> None:
        """``/probe/raw`` at the sample's arrival time."""
        self._put(TOPIC_PROBE_RAW, sample.t,
                  {"force_sensor": _plain(sample.force_sensor), "seq": int(sample.seq), "t": 0.0}, None, False)

    def robot_state(self, state: RobotState) -> None:
        """``/robot/state`` at the state's arrival time (the joints too when the state has them)."""
        q = state.joint_positions if self._joints else None
        if q is None:
            msg = {"tcp_pose": _plain(state.tcp_pose), "tcp_twist": _plain(state.tcp_twist),
                   "running": bool(state.running), "t": 0.0}
        else:
            qd = state.joint_velocities
            msg = {"tcp_pose": _plain(state.tcp_pose), "tcp_twist": _plain(state.tcp_twist),
                   "joint_positions": _plain(q), "joint_velocities": _plain(qd if qd is not None else _NAN6),
                   "running": bool(state.running), "t": 0.0}
        self._put(TOPIC_ROBOT_STATE, state.t, msg, None, False)

    def command(self, t: float, cmd: Command, wrist_seq: int | None = None, probe_seq: int | None = None) -> None:
        """``/control/command`` at cycle time ``t``; ``wrist_seq`` / ``probe_seq``: the newest samples the
        controller had taken in (None: none yet, written as -1)."""
        reasons = cmd.reasons
        self._put(TOPIC_COMMAND, t, {
            "twist": cmd.twist_base.tolist(),
            "hand_wrench_base": cmd.hand_wrench_base.tolist(),
            "probe_force_base": cmd.probe_force_base.tolist(),
            "fixture_active": bool(cmd.fixture_active),
            "reasons": [r.value if hasattr(r, "value") else str(r) for r in reasons] if reasons else [],
            "wrist_seq": -1 if wrist_seq is None else int(wrist_seq),
            "probe_seq": -1 if probe_seq is None else int(probe_seq),
            "t": 0.0,
        }, None, False)

    def truth(
        self, t: float, hand_wrench_base: Any, probe_force_base: Any, tcp_pose: Any, **extra: Any
    ) -> None:
        """``/truth`` (twin only) at time ``t``; ``extra`` fields must be the same on every call. (The loop asks
        :meth:`truth_due` first, so the truth is sampled every ``record.truth_every`` cycles.)"""
        payload = {
            "hand_wrench_base": _plain(hand_wrench_base),
            "probe_force_base": _plain(probe_force_base),
            "tcp_pose": _plain(tcp_pose),
            **extra,
        }
        msg = dict(payload)
        msg["t"] = t
        self._put(TOPIC_TRUTH, t, msg, payload, True)

    def truth_due(self) -> bool:
        """Whether this cycle's truth is to be recorded: every ``record.truth_every``-th call is True (1: all), so a
        long exam's truth is decimated and its accessor is not even called in between."""
        calls = self._truth_calls
        self._truth_calls = calls + 1
        return calls % self._truth_every == 0

    def event(self, t: float, text: str) -> None:
        """``/events``: a line of text at time ``t``."""
        self.write(TOPIC_EVENTS, t, {"text": str(text)})
