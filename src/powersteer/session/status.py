"""The operator's terminal: messages on their own lines, above a status line that is rewritten in place on a
terminal (a new line each time otherwise)."""

from __future__ import annotations

import math
from typing import Any, TextIO

import numpy as np

from powersteer.session.messages import fmt_faults, ms

__all__ = ["status_line", "Terminal"]


def status_line(cmd: Any, st: Any, *, state: str, period_mean_s: float, period_std_s: float, overruns: int,
                faults: Any, dry_run: bool = False) -> str:
    """``[armed] |F_hand| ... |v| ... robot RUNNING period ... overruns ... faults ...`` for one cycle."""
    f = cmd.hand_wrench_base
    fh = math.sqrt(float(f[0]) ** 2 + float(f[1]) ** 2 + float(f[2]) ** 2)
    v = st.tcp_twist if st is not None else np.zeros(6)
    speed = math.sqrt(float(v[0]) ** 2 + float(v[1]) ** 2 + float(v[2]) ** 2)
    mode = "RUNNING" if st is not None and st.running else (st.status if st is not None else "no state")
    line = (f"[{state}] |F_hand| {fh:5.2f} N  |v| {speed * 1e3:6.1f} mm/s  robot {mode}  "
            f"period {ms(period_mean_s)}±{ms(period_std_s)} ms  overruns {overruns}  faults {fmt_faults(faults)}")
    return line + ("  (dry run)" if dry_run else "")


class Terminal:
    """Writes ``powersteer run: <message>`` lines and the status line to ``stream`` (``tty``: in place)."""

    def __init__(self, stream: TextIO, tty: bool, prefix: str = "powersteer run: ") -> None:
        self.stream = stream
        self.tty = tty
        self.prefix = prefix
        self.status_len = 0

    def message(self, text: str) -> None:
        s = self.stream
        if self.tty and self.status_len:
            s.write("\r" + " " * self.status_len + "\r")
            self.status_len = 0
        s.write(f"{self.prefix}{text}\n")
        s.flush()

    def status(self, line: str) -> None:
        out = self.stream
        if self.tty:
            out.write("\r" + line.ljust(self.status_len))
            self.status_len = len(line)
        else:
            out.write(line + "\n")
        out.flush()

    def end(self) -> None:
        """Leave the status line (on a terminal) before the process's last words."""
        if self.tty and self.status_len:
            self.stream.write("\n")
            self.status_len = 0
