"""The shared shape of the incremental stream decoders."""

from __future__ import annotations

from typing import Generic, TypeVar

T = TypeVar("T")


class StreamDecoder(Generic[T]):
    """Base of the incremental decoders: buffering and counters.

    Subclasses implement :meth:`_scan`, which parses ``self._buf`` from index 0, appends complete frames to
    ``out`` and returns how many leading bytes are finished with (consumed as frames or discarded). Whatever
    follows stays buffered for the next :meth:`feed`. A subclass decides only on bytes it has, and waits when
    a decision needs bytes it has not got, so the frames and the counters do not depend on how the stream was
    cut into chunks.

    Counters (cumulative since construction or :meth:`reset`):

    - ``frames_ok``: frames delivered;
    - ``frames_bad``: candidate frames rejected after their start pattern matched (bad CRC, bad terminator,
      bad size, unparsable content; what exactly counts is documented per decoder);
    - ``bytes_discarded``: bytes that did not end up in a delivered frame (separators a protocol allows
      between frames, such as whitespace in text protocols, are not counted).
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.frames_ok = 0
        self.frames_bad = 0
        self.bytes_discarded = 0

    def feed(self, data: bytes | bytearray | memoryview) -> list[T]:
        """Add received bytes; return the frames completed by them (oldest first)."""
        if not isinstance(data, bytes | bytearray | memoryview):
            raise TypeError(f"{type(self).__name__}.feed expects bytes, got {type(data).__name__}")
        self._buf += data
        out: list[T] = []
        used = self._scan(out)
        if used:
            del self._buf[:used]
        return out

    @property
    def pending(self) -> int:
        """Bytes buffered, waiting for the rest of a frame."""
        return len(self._buf)

    def reset(self) -> None:
        """Drop buffered bytes and zero the counters (e.g. after reopening a port)."""
        self._buf.clear()
        self.frames_ok = 0
        self.frames_bad = 0
        self.bytes_discarded = 0

    def _scan(self, out: list[T]) -> int:  # pragma: no cover - abstract
        raise NotImplementedError


class LineStreamDecoder(StreamDecoder[T]):
    """Base of the line-oriented decoders: splits the stream at ``\\n`` and hands each line to :meth:`_line`.

    A line longer than ``max_line`` bytes (not counting its ``\\n``) counts once in ``frames_bad`` and its bytes,
    up to and including the next ``\\n``, in ``bytes_discarded``. ``skip_first_line=True`` discards the first
    line the same way (after construction and after :meth:`reset`) without counting it as bad.

    Subclasses implement :meth:`_line`, which gets one complete line without its ``\\n`` and does the counting
    for it (``frames_ok``, or ``frames_bad`` and ``bytes_discarded``).
    """

    def __init__(self, max_line: int, skip_first_line: bool = False) -> None:
        super().__init__()
        self.max_line = max_line
        self._skip_first = skip_first_line
        self._skipping = skip_first_line  # discarding up to the next newline

    def reset(self) -> None:
        super().reset()
        self._skipping = self._skip_first

    def _scan(self, out: list[T]) -> int:
        buf = self._buf
        n = len(buf)
        pos = 0
        while pos < n:
            nl = buf.find(b"\n", pos)
            end = n if nl == -1 else nl
            if self._skipping:
                self.bytes_discarded += end - pos + (0 if nl == -1 else 1)
                if nl == -1:
                    return n
                self._skipping = False
                pos = nl + 1
                continue
            if end - pos > self.max_line:
                self.frames_bad += 1
                self._skipping = True
                continue
            if nl == -1:
                return pos
            line = bytes(buf[pos:nl])
            pos = nl + 1
            self._line(line, out)
        return pos

    def _line(self, line: bytes, out: list[T]) -> None:  # pragma: no cover - abstract
        raise NotImplementedError
