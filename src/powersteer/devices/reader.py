"""Sensor readers: one thread per device that owns its connection and writes a state table.

The shape follows the seed's "one asynchronous listener per device" (SPEC §2) and cisst's state tables
(protocols.md §4): a reader thread opens the link, feeds every received chunk to the device's incremental
decoder (``powersteer.protocols``), stamps each decoded frame with ``time.monotonic()`` at arrival and the
next sequence number, and writes it to a :class:`~powersteer.devices.statetable.StateTable`. Any number of
consumers read the table (:meth:`SensorReader.latest`, :meth:`SensorReader.poll`).

What the thread survives (it only ends when :meth:`SensorReader.stop` is called):

* bad bytes: garbage, truncated frames and bad CRCs lose the bad frames and at most one good frame next to
  each (the decoder counts them: ``stats.frames_bad``, ``stats.bytes_discarded``), and a frame cut short is
  never spliced with the next into a false reading: the Variense decoder (no checksum) delivers a frame only
  once the next frame starts and no alignment inside it parses better, which holds each sample one frame
  period (its stamp is the arrival of the next frame's first bytes); the Robotiq RTU decoder rejects a
  CRC-good candidate that a good frame starts inside (a cut followed by garbage still passes the CRC-16 with
  probability 2^-16); a load-cell line cut inside its digits and joined to a next line of at most two digits
  (under 100 counts) reads as one plausible number, which no decoder can tell from a genuine line;
* NaN components are passed through as NaN (the controller's input check catches them) and counted
  (``stats.nan_frames``), never dropped;
* a link that cannot be opened, closes, errors or goes silent for ``devices.reader_silence_timeout_s``: the
  reader sets :attr:`SensorReader.last_error` to a message naming the device, the address and the likely fix,
  closes the link and reopens it with exponential back-off (``reader_backoff_initial_s`` doubling up to
  ``reader_backoff_max_s``);
* an unexpected exception anywhere in the loop is reported the same way.

Each problem is logged as a warning (logger ``powersteer.devices``) once per episode: a reconnect loop that
meets the same problem again does not repeat it (``last_error`` and ``stats.errors`` still follow every
occurrence); once the link delivers samples again, the next problem is a new episode and logged again.

The readers for a command-line spec (``robotiq-tcp:HOST[:PORT]``, ``variense:DEV``, ...) are built by
:func:`powersteer.devices.factory.open_wrist` / :func:`~powersteer.devices.factory.open_probe`.
"""

from __future__ import annotations

import errno
import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Generic, TypeVar

from powersteer.devices.errors import DeviceError
from powersteer.devices.params import DevicesParams
from powersteer.devices.statetable import StateTable
from powersteer.protocols._stream import StreamDecoder

__all__ = ["ReaderStats", "SensorReader", "SerialReader"]

log = logging.getLogger("powersteer.devices")

S = TypeVar("S")


@dataclass(frozen=True, slots=True)
class ReaderStats:
    """Counters of a reader, cumulative since it was created (over all connections).

    ``frames_ok`` / ``frames_bad`` / ``bytes_discarded`` are the decoders' counters; ``samples`` the rows
    written to the table (``frames_ok`` minus frames that carry no sample, e.g. raw-mode or transient
    frames, ``frames_skipped``); ``nan_frames`` samples with a NaN component; ``connects`` successful link
    openings and ``reconnects`` those after the first; ``errors`` problems reported through ``last_error``;
    ``overwritten`` rows :meth:`SensorReader.poll` never saw because the ring overtook it; ``rate_hz`` samples
    over the last ``devices.reader_rate_window_s``.
    """

    frames_ok: int
    frames_bad: int
    bytes_discarded: int
    bytes_received: int
    samples: int
    frames_skipped: int
    nan_frames: int
    connects: int
    reconnects: int
    errors: int
    overwritten: int
    rate_hz: float


class _Job:
    """A command for the reader thread; the caller waits on ``done``."""

    __slots__ = ("fn", "done", "result", "error")

    def __init__(self, fn: Callable[[], Any]) -> None:
        self.fn = fn
        self.done = threading.Event()
        self.result: Any = None
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self.result = self.fn()
        except Exception as exc:  # noqa: BLE001 - handed to the caller
            self.error = exc
        finally:
            self.done.set()

    def fail(self, exc: BaseException) -> None:
        self.error = exc
        self.done.set()


class _Silence(Exception):
    """No frame within the silence timeout (message is the full report)."""


class SensorReader(Generic[S]):
    """Base of the device readers: the thread, the table, the counters and the reconnect loop.

    Subclasses set :attr:`kind` (the device name that starts every message) and :attr:`hint` (what to check),
    and implement the link (:meth:`_open`, :meth:`_read`, :meth:`_close`), :meth:`_make_decoder` and
    :meth:`_sample` (a decoded frame -> a sample, or ``None`` for a frame that carries no sample).
    Every hook runs in the reader thread.
    """

    kind: ClassVar[str] = "sensor"
    hint: ClassVar[str] = "check the cable and the device"

    def __init__(self, address: str, devices: DevicesParams | None = None) -> None:
        if devices is None:
            devices = DevicesParams()
        if not isinstance(devices, DevicesParams):
            raise ValueError(
                f"{self.kind}: devices must be a powersteer.devices.params.DevicesParams (cfg.devices), "
                f"got {type(devices).__name__}"
            )
        self.address = address
        self.cfg = devices
        self.table: StateTable[S] = StateTable(devices.reader_table_capacity, name=self.kind)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._connected = False
        self._last_error: str | None = None
        self._warned: set[str] = set()  # the problems logged in this episode (cleared by the next sample)
        self._errors = 0
        self._connects = 0
        self._poll_seq = 0
        self._overwritten = 0
        self._arrivals: deque[float] = deque()
        self._arr_lock = threading.Lock()
        self._decoder: StreamDecoder | None = None
        self._retired = [0, 0, 0]  # frames_ok, frames_bad, bytes_discarded of closed connections
        self._bytes_received = 0
        self._samples = 0
        self._skipped = 0
        self._nan = 0
        self._skip_next = 0
        self._commands: queue.SimpleQueue = queue.SimpleQueue()
        self._last_frame_t = 0.0
        self._bytes_since_frame = 0
        self.first_bytes = b""  # the first bytes received on the newest connection (for diagnosing layouts)

    # ------------------------------------------------------------------ public API
    def start(self) -> SensorReader[S]:
        """Start the reader thread (idempotent). Returns ``self``."""
        if self._thread is not None and self._thread.is_alive():
            return self
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"reader-{self.kind}", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the thread and close the link."""
        self._stop.set()
        th = self._thread
        if th is not None:
            th.join(timeout=timeout_s)
            if th.is_alive():
                log.warning("%s: reader thread did not stop within %.1f s", self.kind, timeout_s)
        self._thread = None

    def __enter__(self) -> SensorReader[S]:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def connected(self) -> bool:
        """True while the link is open (and, for handshaking devices, the handshake succeeded)."""
        return self._connected

    @property
    def last_error(self) -> str | None:
        """The most recent problem, as a message naming device, address and fix.

        It is not cleared when the problem goes away: ``connected`` and the age of :meth:`latest` tell the
        present state.
        """
        return self._last_error

    def latest(self) -> S | None:
        """The newest sample, or ``None`` before the first."""
        row = self.table.latest()
        return None if row is None else row.value

    def age(self, now: float | None = None) -> float:
        """Seconds since the newest sample arrived (``inf`` before the first), on ``time.monotonic``."""
        return self.table.age(now)

    def poll(self) -> list[S]:
        """Samples that arrived since the previous :meth:`poll`, oldest first (one consumer).

        Rows the ring overwrote before this call are lost and counted in ``stats.overwritten``.
        """
        rows, over = self.table.read_since(self._poll_seq)
        if rows:
            self._poll_seq = rows[-1].seq
        self._overwritten += over
        return [r.value for r in rows]

    def wait_for_sample(self, timeout_s: float) -> S:
        """Block until a sample exists (the newest is returned); DeviceError with ``last_error`` otherwise."""
        deadline = time.monotonic() + timeout_s
        while True:
            s = self.latest()
            if s is not None:
                return s
            if time.monotonic() >= deadline:
                why = self._last_error or f"nothing received from {self.address}"
                raise DeviceError(f"{self.kind}: no sample within {timeout_s:.1f} s ({why})")
            time.sleep(0.01)

    @property
    def stats(self) -> ReaderStats:
        dec = self._decoder
        ok, bad, disc = self._retired
        if dec is not None:
            ok, bad, disc = ok + dec.frames_ok, bad + dec.frames_bad, disc + dec.bytes_discarded
        return ReaderStats(
            frames_ok=ok,
            frames_bad=bad,
            bytes_discarded=disc,
            bytes_received=self._bytes_received,
            samples=self._samples,
            frames_skipped=self._skipped,
            nan_frames=self._nan,
            connects=self._connects,
            reconnects=max(self._connects - 1, 0),
            errors=self._errors,
            overwritten=self._overwritten,
            rate_hz=self.rate_hz(),
        )

    def rate_hz(self, now: float | None = None) -> float:
        """Samples per second over the last ``devices.reader_rate_window_s`` (0 when silent)."""
        if now is None:
            now = time.monotonic()
        w = self.cfg.reader_rate_window_s
        with self._arr_lock:
            arr = self._arrivals
            while arr and arr[0] <= now - w:
                arr.popleft()
            n = sum(1 for t in arr if t <= now)
        return n / w

    # ------------------------------------------------------------------ for subclasses
    def _make_decoder(self) -> StreamDecoder:  # pragma: no cover - abstract
        raise NotImplementedError

    def _open(self) -> bytes | None:  # pragma: no cover - abstract
        """Open the link (and handshake). May return bytes already received that belong to the stream."""
        raise NotImplementedError

    def _read(self) -> bytes:  # pragma: no cover - abstract
        """Bytes received, waiting at most ``reader_read_timeout_s``; ``b""`` on timeout; raises on a lost
        link."""
        raise NotImplementedError

    def _close(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _sample(self, t: float, seq: int, frame: Any) -> S | None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _open_error(self, exc: BaseException) -> str:
        if isinstance(exc, DeviceError):
            return str(exc)
        return f"{self.kind}: cannot open {self.address} ({exc}); {self.hint}"

    def _lost_error(self, exc: BaseException) -> str:
        if isinstance(exc, _Silence | DeviceError):
            return str(exc)
        return f"{self.kind}: lost the link to {self.address} ({exc}); reconnecting. {self.hint}"

    def _is_nan(self, sample: S) -> bool:  # pragma: no cover - overridden
        return False

    def _submit(self, fn: Callable[[], Any], what: str, timeout_s: float = 2.0) -> Any:
        """Run ``fn`` in the reader thread (which owns the link) and wait for it; DeviceError on failure."""
        if not self.running:
            raise DeviceError(f"{self.kind}: cannot {what}: the reader is not running; call start() first")
        if not self._connected:
            raise DeviceError(
                f"{self.kind}: cannot {what}: not connected to {self.address} "
                f"({self._last_error or 'connecting'})"
            )
        job = _Job(fn)
        self._commands.put(job)
        if not job.done.wait(timeout_s):
            raise DeviceError(
                f"{self.kind}: cannot {what}: the reader thread did not get to it in {timeout_s} s"
            )
        if job.error is not None:
            raise DeviceError(f"{self.kind}: {what} failed on {self.address}: {job.error}") from None
        return job.result

    def _report(self, text: str) -> None:
        self._last_error = text
        self._errors += 1
        if text not in self._warned:  # once per episode (see the module docstring)
            self._warned.add(text)
            log.warning("%s", text)

    # ------------------------------------------------------------------ the thread
    def _run(self) -> None:
        cfg = self.cfg
        backoff = cfg.reader_backoff_initial_s
        while not self._stop.is_set():
            try:
                self._decoder = self._make_decoder()
                pre = self._open()
            except Exception as exc:  # noqa: BLE001 - the thread must not die
                self._report(self._open_error(exc))
                self._safe_close()
                self._retire_decoder()
                self._stop.wait(backoff)
                backoff = min(backoff * 2.0, cfg.reader_backoff_max_s)
                continue
            self._connects += 1
            self._connected = True
            self.first_bytes = b""
            samples_before = self._samples
            try:
                self._serve(pre)
            except Exception as exc:  # noqa: BLE001 - lost link, silence, or a bug: report and reopen
                self._report(self._lost_error(exc))
            finally:
                self._connected = False
                self._safe_close()
                self._retire_decoder()
                self._fail_commands()
            if self._samples > samples_before:
                backoff = cfg.reader_backoff_initial_s
            if not self._stop.is_set():
                self._stop.wait(backoff)
                backoff = min(backoff * 2.0, cfg.reader_backoff_max_s)

    def _safe_close(self) -> None:
        try:
            self._close()
        except Exception:  # noqa: BLE001 - closing a broken link may fail; nothing to do about it
            pass

    def _retire_decoder(self) -> None:
        dec = self._decoder
        if dec is not None:
            r = self._retired
            self._retired = [r[0] + dec.frames_ok, r[1] + dec.frames_bad, r[2] + dec.bytes_discarded]
            self._decoder = None

    def _fail_commands(self) -> None:
        """Release callers whose commands were queued when the link closed."""
        while True:
            try:
                job = self._commands.get_nowait()
            except queue.Empty:
                return
            job.fail(DeviceError("the link closed before the command was sent"))

    def _serve(self, pre: bytes | None) -> None:
        cfg = self.cfg
        now = time.monotonic()
        self._last_frame_t = now
        self._bytes_since_frame = 0
        if pre:
            self._ingest(pre, now)
        silence = cfg.reader_silence_timeout_s
        while not self._stop.is_set():
            while True:
                try:
                    job = self._commands.get_nowait()
                except queue.Empty:
                    break
                job.run()
            data = self._read()
            now = time.monotonic()
            if data:
                self._ingest(data, now)
            if now - self._last_frame_t > silence:
                raise _Silence(
                    f"{self.kind}: no frame in {silence:.1f} s on {self.address} "
                    f"(got {self._bytes_since_frame} bytes); {self.hint}"
                )

    def _ingest(self, data: bytes, now: float) -> None:
        self._bytes_received += len(data)
        self._bytes_since_frame += len(data)
        if len(self.first_bytes) < 64:
            self.first_bytes += data[: 64 - len(self.first_bytes)]
        dec = self._decoder
        assert dec is not None
        frames = dec.feed(data)
        if not frames:
            return
        self._last_frame_t = now
        self._bytes_since_frame = 0
        table = self.table
        for fr in frames:
            seq = table.seq + 1
            sample = self._sample(now, seq, fr)
            if sample is None:
                continue
            if self._skip_next > 0:
                self._skip_next -= 1
                self._skipped += 1
                continue
            if self._is_nan(sample):
                self._nan += 1
                if self._nan == 1 or self._nan % 100 == 0:
                    self._report(
                        f"{self.kind}: frame with NaN from {self.address} ({self._nan} so far); "
                        "passed on as NaN"
                    )
            table.write(sample, now)
            self._samples += 1
            if self._warned:
                self._warned.clear()  # healthy again: a later problem is a new episode
            with self._arr_lock:
                self._arrivals.append(now)


class SerialReader(SensorReader[S]):
    """A reader on a serial port (pyserial): opens ``device`` at ``baud`` and reads what is there.

    The port is opened exclusively (a second reader on the same port would steal bytes) and its input buffer
    is flushed on every open, so bytes that piled up while nobody read are not taken for new data.
    """

    def __init__(self, device: str, baud: int, devices: DevicesParams | None = None) -> None:
        if not isinstance(device, str) or not device:
            raise ValueError(
                f"{self.kind}: the serial device must be a path such as /dev/ttyUSB0, got {device!r}"
            )
        if isinstance(baud, bool) or not isinstance(baud, int) or baud <= 0:
            raise ValueError(
                f"{self.kind}: baud must be a positive integer (e.g. 9600 or 19200), got {baud!r}"
            )
        super().__init__(device, devices)
        self.device = device
        self.baud = baud
        self._ser: Any = None

    def _open_port(self) -> None:
        import serial

        self._ser = serial.Serial(
            port=self.device,
            baudrate=self.baud,
            timeout=self.cfg.reader_read_timeout_s,
            write_timeout=self.cfg.reader_read_timeout_s * 10,
            exclusive=True,
        )
        self._ser.reset_input_buffer()

    def _open(self) -> bytes | None:
        self._open_port()
        return None

    def _open_error(self, exc: BaseException) -> str:
        # pyserial's SerialException is an OSError carrying the errno of the failed open()
        if not isinstance(exc, DeviceError) and getattr(exc, "errno", None) == errno.EACCES:
            return (f"{self.kind}: cannot open {self.address} ({exc}): permission denied. Serial devices belong to "
                    "the 'dialout' group: add your user to it (as root: usermod -aG dialout <user>, then log out "
                    "and back in), or give the device a udev rule that grants access (e.g. GROUP=\"dialout\", "
                    "MODE=\"0660\")")
        return super()._open_error(exc)

    def _read(self) -> bytes:
        ser = self._ser
        n = ser.in_waiting
        return ser.read(min(max(n, 1), 4096))

    def _write(self, data: bytes) -> None:
        self._ser.write(data)
        self._ser.flush()

    def _close(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            ser.close()

