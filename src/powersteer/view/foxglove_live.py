"""Foxglove live: the run's topics on ``foxglove-sdk``'s WebSocket server, as the MCAP log has them.

:class:`FoxgloveLive` is a :class:`~powersteer.session.channels.SideChannel`: it attaches a bounded tap to the
session and, from its own thread, publishes each cycle's ``/control/command`` and ``/robot/state``, each new
``/wrist/raw`` and ``/probe/raw`` sample, and the operator's messages on ``/events``. The messages are made by the
recorder's own methods (:class:`_LivePublisher` is a :class:`~powersteer.record.Recorder` whose ``_put`` publishes
instead of writing a file), so fields, names and times are the log's. Every channel is opened through ONE
function, :func:`record_channel_spec`, which takes the topic's message encoding and schema from
:mod:`powersteer.record`: a change of the log's encoding is a change there.

Not published live: ``/truth`` (the twin's ground truth is read in the loop's thread only) and
``/wrist/compensated`` (the controller's intermediate value is not in the snapshot); ``/events`` carries the
operator's messages (the log's events are written by the loop itself).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from powersteer import record
from powersteer.session.channels import SideChannelError, Tap

if TYPE_CHECKING:
    from powersteer.session.session import Session

__all__ = ["FoxgloveLive", "ChannelSpec", "record_channel_spec", "LIVE_TOPICS"]

#: the log's topics published live (and, with the contact-force hold, its /control/hold as the log has it)
LIVE_TOPICS = (record.TOPIC_WRIST_RAW, record.TOPIC_PROBE_RAW, record.TOPIC_ROBOT_STATE, record.TOPIC_COMMAND,
               record.TOPIC_EVENTS)


class ChannelSpec(tuple):
    """``(message_encoding, schema_name, schema_encoding, schema_data, encode)``: how one topic is written."""

    message_encoding = property(lambda s: s[0])
    schema_name = property(lambda s: s[1])
    schema_encoding = property(lambda s: s[2])
    schema_data = property(lambda s: s[3])
    encode = property(lambda s: s[4])


def record_channel_spec(topic: str, payload: Mapping[str, Any]) -> ChannelSpec:
    """The ONE adapter between the log's format and the live channels: the encoding and the schema the recorder
    gives ``topic`` for a first message ``payload`` (its fields, ``t`` excluded), and the function that encodes a
    message (``payload`` plus ``t``) to bytes. Today: JSON messages with a JSON schema
    (:func:`powersteer.record.topic_codec`'s ``"json"`` codec)."""
    c = record.topic_codec(topic, payload, encoding="json")
    return ChannelSpec((c.message_encoding, c.schema_name, c.schema_encoding, c.schema_data, c.encode))


class _LivePublisher(record.Recorder):
    """The recorder's message methods (``wrist_raw``, ``probe_raw``, ``robot_state``, ``command``, ``event``),
    publishing to a foxglove context instead of a file."""

    def __init__(self, context: Any, spec: Callable[[str, Mapping[str, Any]], ChannelSpec] = record_channel_spec,
                 robot_joints: bool = True):
        # no file: only what _put below uses (and the robot state's choice of fields, record.robot_joints)
        self._ctx = context
        self._spec = spec
        self._joints = robot_joints
        self._live: dict[str, tuple[Any, Any]] = {}
        self.messages_written = 0

    def _put(self, topic: str, t: float, msg: dict[str, Any], payload: Mapping[str, Any] | None,
             check: bool) -> None:
        msg["t"] = t = float(t)
        entry = self._live.get(topic)
        if entry is None:
            entry = self._open(topic, payload if payload is not None else {k: v for k, v in msg.items() if k != "t"})
        ch, encode = entry
        if ch.has_sinks():
            ch.log(encode(msg), log_time=int(t * 1e9))
            self.messages_written += 1

    def _open(self, topic: str, payload: Mapping[str, Any]) -> tuple[Any, Any]:
        import foxglove

        spec = self._spec(topic, payload)
        schema = foxglove.Schema(name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data)
        ch = foxglove.Channel(topic, schema=schema, message_encoding=spec.message_encoding, context=self._ctx)
        entry = self._live[topic] = (ch, spec.encode)
        return entry

    def open_all(self, snap: Any) -> None:
        """Advertise every live topic at once (a client sees them before the first cycle of each)."""
        self._publish(snap, force=True)
        if record.TOPIC_EVENTS not in self._live:
            self._open(record.TOPIC_EVENTS, {"text": ""})

    def _publish(self, s: Any, force: bool = False, last: dict[str, Any] | None = None) -> None:
        last = last if last is not None else {}
        if s.wrist is not None and (force or last.get("wrist") != s.wrist.seq):
            self.wrist_raw(s.wrist)
            last["wrist"] = s.wrist.seq
        if s.probe is not None and (force or last.get("probe") != s.probe.seq):
            self.probe_raw(s.probe)
            last["probe"] = s.probe.seq
        if s.state is not None and (force or last.get("state") is not s.state):
            self.robot_state(s.state)
            last["state"] = s.state
        self.command(s.t, s.command, s.wrist.seq if s.wrist is not None else None,
                     s.probe.seq if s.probe is not None else None)
        if s.hold is not None:   # the contact-force hold's /control/hold, as the log has it (absent in pose mode)
            self.write(record.TOPIC_HOLD, s.t, s.hold)

    def close(self) -> None:
        for ch, _ in self._live.values():
            ch.close()


class FoxgloveLive:
    """``--foxglove [PORT]``: foxglove-sdk's live WebSocket server with the log's topics; a SideChannel.

    ``host``: the bind (loopback by default; the Foxglove protocol has no authentication, so a non-loopback bind
    is refused unless ``allow_remote``); ``port`` 0: any free port (see :attr:`port` after start).
    """

    def __init__(self, cfg: Any, port: int | None = None, host: str = "127.0.0.1", *,
                 say: Callable[[str], None] | None = None, allow_remote: bool = False) -> None:
        self.cfg = cfg
        self.port = cfg.view.foxglove_port if port is None else int(port)
        self.host = host
        self.say = say
        if host not in ("127.0.0.1", "localhost", "::1") and not allow_remote:
            raise ValueError(f"--foxglove serves without authentication: bind it to 127.0.0.1, not {host}")
        self.tap: Tap | None = None
        self.session: Session | None = None
        self.server: Any = None
        self.publisher: _LivePublisher | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.error: BaseException | None = None

    def start(self, session: Session) -> None:
        try:
            import foxglove
        except ImportError:
            raise SideChannelError("--foxglove needs foxglove-sdk (pip install 'foxglove-sdk==0.30.3', in "
                                   "requirements.lock)") from None
        ctx = foxglove.Context()
        try:
            self.server = foxglove.start_server(name="powersteer", host=self.host, port=self.port, context=ctx)
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types for a bind that fails
            raise SideChannelError(f"foxglove live: cannot serve on {self.host}:{self.port}: {exc}. Pick another "
                                   "port (--foxglove PORT) or stop what uses it") from None
        self.port = int(self.server.port)
        self.session = session
        self.publisher = _LivePublisher(ctx, robot_joints=self.cfg.record.robot_joints)
        self.tap = session.attach(Tap(maxlen=self.cfg.view.tap_maxlen))
        self._thread = threading.Thread(target=self._run, name="foxglove-live", daemon=True)
        self._thread.start()
        if self.say is not None:
            self.say(f"foxglove live: ws://{self.host}:{self.port} (Foxglove: Open connection > Foxglove WebSocket)")

    def _run(self) -> None:
        pub, tap = self.publisher, self.tap
        period = 1.0 / self.cfg.view.update_hz
        last: dict[str, Any] = {}
        opened = False
        try:
            while True:
                stopping = self._stop.wait(period)
                snaps = tap.drain()
                if snaps and not opened:
                    pub.open_all(snaps[0])
                    opened = True
                for s in snaps:
                    pub._publish(s, last=last)
                for t, text in tap.drain_notes():
                    pub.event(t, text)
                if stopping:
                    return
        except BaseException as exc:  # noqa: BLE001 - kept for close(); the run goes on without the live topics
            self.error = exc

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        s, tap = self.session, self.tap
        if s is not None and tap is not None and tap in s.taps:
            s.taps.remove(tap)
        if self.publisher is not None:
            self.publisher.close()
        if self.server is not None:
            try:
                self.server.stop()
            except Exception:  # noqa: BLE001 - closing must not raise
                pass
            self.server = None

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"


def layout() -> Any:
    """A Foxglove layout for the live topics (and the log's): hand force, contact force, commanded and measured
    speed, the commanded twist, and the events (``docs/foxglove-layout.json`` is this, written by
    ``python -m powersteer.view.foxglove_live --layout FILE``)."""
    import foxglove.layouts as fl

    cmd, st, ev = record.TOPIC_COMMAND, record.TOPIC_ROBOT_STATE, record.TOPIC_EVENTS

    def plot(title: str, series: list[tuple[str, str]], unit: str) -> Any:
        return fl.PlotPanel(title=f"{title} ({unit})", config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=v, label=label, timestamp_method="receiveTime") for v, label in series],
            show_legend=True))

    force = plot("hand force, base frame", [(f"{cmd}.hand_wrench_base[{i}]", f"F{a}") for i, a in enumerate("xyz")],
                 "N")
    contact = plot("contact force (probe), base frame",
                   [(f"{cmd}.probe_force_base[{i}]", f"F{a}") for i, a in enumerate("xyz")], "N")
    speed = plot("commanded and measured TCP velocity, base frame",
                 [(f"{cmd}.twist[{i}]", f"v{a} commanded") for i, a in enumerate("xyz")]
                 + [(f"{st}.tcp_twist[{i}]", f"v{a} measured") for i, a in enumerate("xyz")], "m/s")
    raw = fl.RawMessagesPanel(title="events", config=fl.RawMessagesConfig(topic_path=ev))
    reasons = fl.RawMessagesPanel(title="reasons", config=fl.RawMessagesConfig(topic_path=f"{cmd}.reasons"))
    left = fl.SplitContainer(direction="column", items=[fl.SplitItem(content=force), fl.SplitItem(content=contact),
                                                        fl.SplitItem(content=speed)])
    right = fl.SplitContainer(direction="column", items=[fl.SplitItem(content=raw), fl.SplitItem(content=reasons)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=left), fl.SplitItem(proportion=1, content=right)]))


if __name__ == "__main__":
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog="python -m powersteer.view.foxglove_live",
                                 description="write the Foxglove layout of the live topics")
    ap.add_argument("--layout", required=True, metavar="FILE", help="where to write the layout JSON")
    a = ap.parse_args()
    import json as _json

    text = _json.dumps(_json.loads(layout().to_json()), indent=2) + "\n"
    with open(a.layout, "w", encoding="utf-8") as f:
        f.write(text)
    print(a.layout, file=sys.stderr)
