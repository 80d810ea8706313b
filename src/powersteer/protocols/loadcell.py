"""Honeywell Model 31 load cell read by an Arduino's 10-bit ADC: ASCII lines of counts.

One decimal count 0..1023 per line, ``\\r\\n``-terminated, as ``Serial.println(analogRead(pin))`` prints it
(``"512\\r\\n"``). The exact string the seed's Arduino sketch printed was not researched (**unconfirmed**);
a bare ``\\n`` terminator and surrounding spaces are accepted too.

Converting counts to volts needs the ADC reference voltage and full-scale count, which are configuration
(``devices.loadcell_adc_reference_v``, ``devices.loadcell_adc_max_count``), passed in by the caller.
"""

from __future__ import annotations

from typing import NamedTuple

from ._stream import LineStreamDecoder

__all__ = ["ADC_MAX_COUNT", "LoadcellFrame", "LoadcellDecoder", "encode_line", "counts_to_volts"]

ADC_MAX_COUNT = 1023  # a 10-bit ADC's largest reading


class LoadcellFrame(NamedTuple):
    """One line: the ADC count (an int; NaN only from a ``nan`` line with ``allow_nan=True``)."""

    count: int | float


def encode_line(count: int, max_count: int = ADC_MAX_COUNT) -> bytes:
    """``count`` as the Arduino prints it: decimal digits + ``\\r\\n``."""
    if isinstance(count, bool) or not isinstance(count, int):
        raise ValueError(f"an ADC count is an integer, got {count!r}")
    if not 0 <= count <= max_count:
        raise ValueError(f"ADC count {count} is outside 0..{max_count}")
    return b"%d\r\n" % count


def counts_to_volts(count: float, reference_v: float, max_count: int = ADC_MAX_COUNT) -> float:
    """ADC counts -> volts at the ADC input (Arduino: V = count x Vref / 1023)."""
    if reference_v <= 0 or max_count <= 0:
        raise ValueError("reference voltage and full-scale count must be positive")
    return count * reference_v / max_count


class LoadcellDecoder(LineStreamDecoder[LoadcellFrame]):
    """Incremental line decoder.

    A line (up to ``\\n``; a trailing ``\\r`` and surrounding spaces/tabs are stripped) that is a plain
    decimal integer in 0..``max_count`` is a frame. Empty lines are separators. Any other line, an
    out-of-range number included, counts in ``frames_bad`` and its bytes in ``bytes_discarded``; a line
    longer than ``max_line`` counts as one bad frame and is discarded up to its ``\\n``.

    Exactness: counts are exact per line. Garbage without a newline joins the next line, which is then lost
    as one bad frame; garbage that is itself a line of digits in range (e.g. the tail of a line cut when the
    port was opened) cannot be told from data. ``skip_first_line=True`` drops the first line unconditionally
    (counted in ``bytes_discarded``, not ``frames_bad``) for that reason.

    A line cut short (bytes lost on the link) joins the next line. If the cut kept a ``\\r`` the joined line is
    bad; if it kept only digits, they run on into the next line's and make one number, which is in range only
    when the next line has at most two digits (a head of at least one digit without a leading zero and a next
    line of n digits give at least 10^n, and n = 3 gives at least 1100 > 1023): a false count can therefore
    appear only where the next reading is under 100 counts (above 20 N at the default calibration of 512 counts
    at rest and 0.0488 N per count). Its bytes are exactly a genuine line's, so no decoder can reject it.

    ``allow_nan=True`` delivers a ``nan`` line (any case: what Arduino's ``Serial.println`` prints for a float
    NaN) as a frame with ``count = nan`` instead of a bad frame, so a reader can pass it on.
    """

    def __init__(
        self,
        max_count: int = ADC_MAX_COUNT,
        max_line: int = 32,
        skip_first_line: bool = False,
        allow_nan: bool = False,
    ) -> None:
        if max_count < 1 or max_line < 1:
            raise ValueError("max_count and max_line must be positive")
        super().__init__(max_line, skip_first_line)
        self.max_count = max_count
        self.allow_nan = bool(allow_nan)

    def _line(self, line: bytes, out: list[LoadcellFrame]) -> None:
        text = line.strip(b" \t\r")
        if not text:
            return
        if text.isdigit() and len(text) <= 7:  # isdigit on bytes: ASCII 0-9 only
            v = int(text)
            if v <= self.max_count:
                out.append(LoadcellFrame(v))
                self.frames_ok += 1
                return
        elif self.allow_nan and text.lower() == b"nan":
            out.append(LoadcellFrame(float("nan")))
            self.frames_ok += 1
            return
        self.frames_bad += 1
        self.bytes_discarded += len(line) + 1
