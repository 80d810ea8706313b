"""Variense FSE103 3-axis probe sensor on USB CDC-ACM (protocols.md §3).

:class:`VarienseReader` detects the frame layout (the public 20-byte ``0D 14 'f'|'r' ... FF`` or the seed's
18-byte ``00 ... FF``; which one the project's unit sends is unconfirmed) and reports it in :attr:`layout`.
It publishes :class:`~powersteer.core.types.ProbeSample` ``[Fx, Fy, Fz]`` in the sensor frame from force
frames (public type ``'f'``, or any seed frame); raw frames (public type ``'r'``) carry uncalibrated values,
so they are counted (``stats.frames_skipped``) and kept in :attr:`latest_raw` but never published as force.

Commands are single bytes: :meth:`zero` sends ``z`` (the sensor resets its offset), :meth:`set_output` sends
``f`` or ``r``. The ``devices.variense_discard_after_command`` frames after a command are transient (a public
driver discards 5) and are dropped, counted in ``stats.frames_skipped``.
"""

from __future__ import annotations

import numpy as np

from powersteer.core.types import ProbeSample
from powersteer.devices.params import DevicesParams
from powersteer.devices.reader import SerialReader
from powersteer.protocols import variense as vp

__all__ = ["VarienseReader"]


class VarienseReader(SerialReader[ProbeSample]):
    """See the module docstring. ``layout``: ``"auto"`` (detect), ``"public"`` or ``"seed"``."""

    kind = "variense"
    hint = "is the sensor plugged in?"

    def __init__(
        self,
        device: str = "/dev/ttyACM0",
        baud: int = 9600,
        layout: str = "auto",
        *,
        devices: DevicesParams | None = None,
    ) -> None:
        if layout not in ("auto", "public", "seed"):
            raise ValueError(
                f"variense: layout must be 'auto' (detect), 'public' (20-byte 0x0D 0x14 frames) or 'seed' "
                f"(18-byte 0x00 frames), got {layout!r}"
            )
        super().__init__(device, baud, devices)
        self.requested_layout = layout
        self._detected: str | None = None if layout == "auto" else layout
        self.latest_raw: tuple[float, float, float] | None = None

    @property
    def layout(self) -> str | None:
        """The frame layout in use: ``"public"`` or ``"seed"`` once detected (``None`` before)."""
        dec = self._decoder
        if dec is not None and dec.layout is not None:
            self._detected = dec.layout
        return self._detected

    def _make_decoder(self) -> vp.VarienseDecoder:
        return vp.VarienseDecoder(self.requested_layout)  # type: ignore[arg-type]

    def _sample(self, t: float, seq: int, frame: vp.VarienseFrame) -> ProbeSample | None:
        self._detected = frame.layout
        if frame.kind == "r":
            self.latest_raw = frame.force
            self._skipped += 1
            return None
        return ProbeSample(t=t, seq=seq, force_sensor=np.array(frame.force, dtype=float))

    def _is_nan(self, sample: ProbeSample) -> bool:
        return bool(np.isnan(sample.force_sensor).any())

    def _command(self, cmd: bytes, what: str, timeout_s: float) -> None:
        def send() -> None:
            self._write(cmd)
            self._skip_next = self.cfg.variense_discard_after_command

        self._submit(send, what, timeout_s)

    def zero(self, timeout_s: float = 2.0) -> None:
        """Send ``z``: the sensor takes its current reading as the new zero. DeviceError if not connected."""
        self._command(vp.CMD_ZERO, "send the zero command 'z'", timeout_s)

    def set_output(self, mode: str, timeout_s: float = 2.0) -> None:
        """``"force"`` (command ``f``, calibrated) or ``"raw"`` (``r``; raw frames are not published)."""
        cmds = {"force": vp.CMD_FORCE, "raw": vp.CMD_RAW}
        if mode not in cmds:
            raise ValueError(f"variense: output mode must be 'force' or 'raw', got {mode!r}")
        self._command(cmds[mode], f"select {mode} output", timeout_s)
