"""What the sensor-reader and sensor-emulator tests share: the twin hub, a reader on an emulator, waiting, and
matching what a reader delivered against what an emulator sent.

Import explicitly; a module-scoped hub fixture is made per test file with its own noise seed::

    from device_helpers import hub_fixture, reader_on, wait_until

    hub = hub_fixture(seed=2)
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import pytest

from powersteer.config import Config, DevicesConfig


def fast_devices(**overrides: Any) -> DevicesConfig:
    """Reader timings short enough for tests: 0.5 s of silence is a dropout, re-connects back off 0.05-0.2 s."""
    return DevicesConfig(reader_silence_timeout_s=0.5, reader_backoff_initial_s=0.05, reader_backoff_max_s=0.2,
                         **overrides)


def hub_fixture(seed: int):
    """A module-scoped fixture: a running :class:`TwinHub` on a static twin whose sensor noise has ``seed``."""

    @pytest.fixture(scope="module")
    def hub():
        # imported here: MuJoCo is loaded only by the files that run a twin (they set MUJOCO_GL first)
        from powersteer.emulators.hub import TwinHub
        from powersteer.twin import Twin

        h = TwinHub(Twin(Config(), "static", seed=seed)).start()
        yield h
        h.stop()

    return hub


class quiet:
    """The twin's sensor noise off for a block (a static twin then reads exact constants)."""

    def __init__(self, hub):
        self.hub = hub

    def __enter__(self):
        self.hub.call(self.hub.twin.set_noise, False)
        time.sleep(0.05)  # samples already in flight were taken with noise

    def __exit__(self, *exc):
        self.hub.call(self.hub.twin.set_noise, True)


@contextmanager
def reader_on(emu: Any, open_reader: Callable[[Any], Any], wait_s: float = 2.0) -> Iterator[tuple[Any, Any]]:
    """``emu`` started, ``open_reader(emu)`` started on it and its first sample awaited; yields ``(emu, reader)``.

    On exit the reader is stopped, then the emulator closed.
    """
    emu = emu.start()
    try:
        rd = open_reader(emu).start()
        try:
            rd.wait_for_sample(wait_s)
            yield emu, rd
        finally:
            rd.stop()
    finally:
        emu.close()


def wait_until(pred, timeout=2.0, poll_s=0.01):
    """``pred()``'s first truthy value, asked every ``poll_s``; AssertionError after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(poll_s)
    raise AssertionError(f"condition not met within {timeout} s")


def collect(rd, seconds):
    """The samples a reader delivers over the next ``seconds`` (what was waiting before is dropped)."""
    rd.poll()
    time.sleep(seconds)
    return rd.poll()


def values(samples, field="wrench_sensor"):
    """Each sample's ``field`` as a tuple (comparable with :func:`intact`)."""
    return [tuple(getattr(s, field).tolist()) for s in samples]


def intact(emu, quantize):
    """What ``emu`` sent in frames that were not damaged, each as ``quantize(values)`` (the wire's rounding)."""
    return [quantize(h.values) for h in list(emu.history) if h.intact]


def align(got, sent):
    """Index i with sent[i : i + len(got)] == got (the reader saw a contiguous run of what was sent)."""
    for i in range(len(sent) - len(got) + 1):
        if sent[i] == got[0] and sent[i : i + len(got)] == got:
            return i
    raise AssertionError(f"the reader's {len(got)} values are not a contiguous run of the {len(sent)} sent")
