"""The device factories: a command-line spec in, an (unstarted) reader out.

:func:`open_wrist` takes ``robotiq-tcp:HOST[:PORT]`` or ``robotiq-serial:DEV``; :func:`open_probe` takes
``variense:DEV``, ``loadcell:DEV`` or ``none``. A new sensor registers its spec here (and in the
``*_SPECS`` lists that the error messages print). The readers themselves (:mod:`powersteer.devices.reader`
and its subclasses) do not know this module: the arrows point from here to them.
"""

from __future__ import annotations

from typing import Any

from powersteer.devices.loadcell import LoadCellReader
from powersteer.devices.params import DevicesParams
from powersteer.devices.reader import SensorReader
from powersteer.devices.robotiq import RobotiqSerialReader, RobotiqTcpReader
from powersteer.devices.variense import VarienseReader

__all__ = ["PROBE_SPECS", "WRIST_SPECS", "open_probe", "open_wrist"]

WRIST_SPECS = (
    "robotiq-tcp:HOST[:PORT] (the Robotiq stream through the UR controller; PORT defaults to "
    "devices.robotiq_stream_port, an IPv6 HOST goes in brackets)",
    "robotiq-serial:DEV (the sensor on RS-485/USB, e.g. robotiq-serial:/dev/ttyUSB0)",
)
PROBE_SPECS = (
    "variense:DEV (the FSE103, e.g. variense:/dev/ttyACM0; 'variense' alone uses devices.variense_port)",
    "loadcell:DEV (the Arduino load cell, e.g. loadcell:/dev/ttyACM1)",
    "none (no probe sensor)",
)


def _devices(cfg: Any) -> DevicesParams:
    if cfg is None:
        return DevicesParams()
    if isinstance(cfg, DevicesParams):
        return cfg
    dev = getattr(cfg, "devices", None)
    if isinstance(dev, DevicesParams):
        return dev
    raise ValueError(f"expected a powersteer Config (or its .devices), got {type(cfg).__name__}")


def _bad(kind: str, spec: str, why: str, accepted: tuple[str, ...]) -> ValueError:
    lines = "\n  ".join(accepted)
    return ValueError(f"bad {kind} sensor spec {spec!r}: {why}. Accepted forms:\n  {lines}")


def _host_port(rest: str, default_port: int, spec: str) -> tuple[str, int]:
    if rest.startswith("["):
        end = rest.find("]")
        if end == -1:
            raise _bad("wrist", spec, "an IPv6 address in brackets needs the closing ']'", WRIST_SPECS)
        host, tail = rest[1:end], rest[end + 1 :]
        if tail and not tail.startswith(":"):
            raise _bad("wrist", spec, f"unexpected {tail!r} after the address", WRIST_SPECS)
        has_port, port_text = bool(tail), tail[1:]
    elif rest.count(":") > 1:
        raise _bad("wrist", spec, "an IPv6 address must be written in brackets, e.g. [fe80::1]:63351",
                   WRIST_SPECS)
    else:
        host, sep, port_text = rest.partition(":")
        has_port = bool(sep)
    if not host:
        raise _bad("wrist", spec, "the host is missing", WRIST_SPECS)
    if not has_port:
        return host, default_port
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise _bad("wrist", spec, f"port {port_text!r} is not a number in 1..65535", WRIST_SPECS)
    return host, int(port_text)


def open_wrist(spec: str, cfg: Any = None) -> SensorReader:
    """A wrist-sensor reader (not started) for ``robotiq-tcp:HOST[:PORT]`` or ``robotiq-serial:DEV``.

    ``cfg`` is the :class:`~powersteer.config.Config` (or its ``devices`` section); ports, baud and the
    reader's timing come from it. A bad spec raises ValueError listing the accepted forms.
    """
    dev = _devices(cfg)
    if not isinstance(spec, str):
        raise _bad("wrist", repr(spec), "a spec is a string", WRIST_SPECS)
    kind, sep, rest = spec.strip().partition(":")
    if kind == "robotiq-tcp":
        if not rest:
            raise _bad("wrist", spec, "the host is missing", WRIST_SPECS)
        host, port = _host_port(rest, dev.robotiq_stream_port, spec)
        return RobotiqTcpReader(host, port, dev.robotiq_command_port, devices=dev)
    if kind == "robotiq-serial":
        if not rest:
            raise _bad("wrist", spec, "the serial device is missing", WRIST_SPECS)
        return RobotiqSerialReader(rest, dev.robotiq_serial_baud, devices=dev)
    raise _bad("wrist", spec, f"unknown sensor {kind!r}", WRIST_SPECS)


def open_probe(spec: str, cfg: Any = None) -> SensorReader | None:
    """A probe-sensor reader (not started) for ``variense:DEV`` or ``loadcell:DEV``; ``None`` for ``none``."""
    dev = _devices(cfg)
    if not isinstance(spec, str):
        raise _bad("probe", repr(spec), "a spec is a string", PROBE_SPECS)
    s = spec.strip()
    if s == "none":
        return None
    kind, sep, rest = s.partition(":")
    if kind == "variense":
        if sep and not rest:
            raise _bad("probe", spec, "the serial device is missing", PROBE_SPECS)
        return VarienseReader(rest or dev.variense_port, dev.variense_baud, dev.variense_layout, devices=dev)
    if kind == "loadcell":
        if not rest:
            raise _bad("probe", spec, "the serial device is missing", PROBE_SPECS)
        return LoadCellReader(rest, dev.loadcell_baud, devices=dev)
    raise _bad("probe", spec, f"unknown sensor {kind!r}", PROBE_SPECS)
