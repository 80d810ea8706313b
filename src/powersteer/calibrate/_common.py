"""What every calibration module shares: the error type, the file-format version, the timestamp."""

from __future__ import annotations

from datetime import datetime

__all__ = ["FILE_FORMAT", "CalibrationError"]


#: version of the calibration file layout
FILE_FORMAT = 1


class CalibrationError(ValueError):
    """A calibration cannot start or go on; the message says why and what to do."""


def _now() -> str:
    return datetime.now().astimezone().isoformat(timespec="seconds")

