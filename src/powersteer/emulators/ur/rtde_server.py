"""The emulated controller's RTDE server (TCP 30004): handshake, recipes, input packages and the output stream.

One :class:`RtdeSession` per client connection. The output stream is sent from the controller's per-cycle hook
(:meth:`RtdeServer.stream`, under ``hub.lock``), never blocking on a socket.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from powersteer.emulators.ur.common import (
    _BIT_IN,
    _BIT_OUT,
    _DOUBLE_IN,
    _DOUBLE_OUT,
    _INT_IN,
    _INT_OUT,
    _ZERO_BY_TYPE,
    TOOL_DIGITAL_OUTPUT_MODES,
    TOOL_OUTPUT_MODES,
    Conn,
)
from powersteer.protocols import rtde

if TYPE_CHECKING:
    from powersteer.emulators.ur.controller import UrEmulator

#: the tool-mode input fields -> which mode they set (-1 = tool output mode, 0 / 1 = digital output 0 / 1)
_TOOL_MODE_IN = {"tool_output_mode": -1, "tool_digital_output0_mode": 0, "tool_digital_output1_mode": 1}


@dataclass(eq=False)
class RtdeSession:
    conn: Conn
    protocol: int = 2
    output: rtde.Recipe | None = None
    output_period_s: float = 0.0
    next_send_t: float = 0.0
    inputs: dict[int, rtde.Recipe] = field(default_factory=dict)
    next_input_id: int = 1
    started: bool = False
    #: a START waiting for the next controller cycle (the hub thread starts the session and acknowledges it)
    start_pending: bool = False
    start_done: threading.Event = field(default_factory=threading.Event)
    start_acked: bool = False
    #: controller time of the cycle the stream started at (packages follow at start_t + k * output_period_s)
    start_t: float = 0.0
    sent: int = 0
    dropped: int = 0
    bad_inputs: int = 0


class RtdeServer:
    """RTDE on one controller (``ctl``): its sessions and which session owns which input field."""

    def __init__(self, ctl: UrEmulator) -> None:
        self.ctl = ctl
        self.sessions: list[RtdeSession] = []
        self.owners: dict[str, RtdeSession] = {}

    def serve(self, conn: Conn) -> None:
        ctl = self.ctl
        s = RtdeSession(conn)
        with ctl.hub.lock:
            self.sessions.append(s)
        dec = rtde.PacketDecoder()
        try:
            while not conn.closed:
                data = conn.sock.recv(65536)
                if not data:
                    return
                for pkt in dec.feed(data):
                    self._packet(s, pkt)
        finally:
            with ctl.hub.lock:
                if s in self.sessions:
                    self.sessions.remove(s)
                for name in [n for n, o in self.owners.items() if o is s]:
                    del self.owners[name]

    def _packet(self, s: RtdeSession, pkt: rtde.Packet) -> None:
        ctl = self.ctl
        T = rtde.PackageType
        typ, payload = pkt.type, pkt.payload
        if typ == T.REQUEST_PROTOCOL_VERSION:
            if len(payload) != 2:
                return
            v = rtde.decode_request_protocol_version(payload)
            ok = v in (1, 2)
            if ok:
                s.protocol = v
            s.conn.send_reply(rtde.encode_accepted(T.REQUEST_PROTOCOL_VERSION, ok))
        elif typ == T.GET_URCONTROL_VERSION:
            s.conn.send_reply(rtde.encode_urcontrol_version(*ctl.version))
        elif typ == T.CONTROL_PACKAGE_SETUP_OUTPUTS:
            self._setup_outputs(s, payload)
        elif typ == T.CONTROL_PACKAGE_SETUP_INPUTS:
            self._setup_inputs(s, payload)
        elif typ == T.CONTROL_PACKAGE_START:
            self._start(s)
        elif typ == T.CONTROL_PACKAGE_PAUSE:
            with ctl.hub.lock:
                s.started = False
            s.conn.send_reply(rtde.encode_accepted(T.CONTROL_PACKAGE_PAUSE, True))
        elif typ == T.DATA_PACKAGE:
            self._apply_inputs(s, payload)
        elif typ == T.TEXT_MESSAGE:
            try:
                ctl.log("client: " + rtde.decode_text_message(payload).message)
            except ValueError:
                pass

    def _start(self, s: RtdeSession) -> None:
        """START takes effect at the next controller cycle: the hub thread starts the stream there and sends
        the acknowledgement at once (:meth:`stream`), so the packages follow on the recipe's cycle boundaries
        counted from that cycle, the first one full output period after the acknowledgement."""
        ctl = self.ctl
        T = rtde.PackageType
        with ctl.hub.lock:
            ok = s.output is not None or bool(s.inputs)
            wait = ok and not s.started
            if wait:
                s.start_done.clear()
                s.start_acked = False
                s.start_pending = True
        if not wait:  # refused, or already started: answer now
            s.conn.send_reply(rtde.encode_accepted(T.CONTROL_PACKAGE_START, ok))
            return
        while not s.start_done.wait(0.1):  # a stalled controller answers when it runs again
            if s.conn.closed or ctl.stopping:
                return
        if not s.start_acked:  # the hub thread could not send it without blocking: send it from here
            s.conn.send_reply(rtde.encode_accepted(T.CONTROL_PACKAGE_START, True))

    def _setup_outputs(self, s: RtdeSession, payload: bytes) -> None:
        ctl = self.ctl
        T = rtde.PackageType
        if s.protocol == 2:
            try:
                freq, names = rtde.decode_setup_outputs(payload)
            except ValueError:
                freq, names = 0.0, []
        else:  # v1: names only; the controller streams at its base rate
            freq, names = ctl.max_hz, payload.decode("ascii", "replace").split(",")
            if names and names[-1] == "":
                names.pop()
        rid, types = rtde.answer_setup(names, ctl.output_fields, 1)
        # The RTDE guide (CONTROL_PACKAGE_SETUP_OUTPUTS): "For CB-Series robots the frequency must be between 1
        # and 125 Hz and the output rate will be according to floor(125 / frequency), while for e-Series robots
        # the frequency can go up to 500 Hz." It does not say what a controller answers to a frequency outside
        # that range; URCL refuses one before asking (rtde_client.cpp setTargetFrequency: "Invalid target
        # frequency of RTDE connection"). The emulator refuses it as it refuses any invalid recipe: recipe id 0
        # with the field types (see module docstring), so a client that asks for too much fails at setup here
        # rather than running at a rate it did not ask for.
        if not (math.isfinite(freq) and 1.0 <= freq <= ctl.max_hz * (1.0 + 1e-12)):
            rid = 0
        with ctl.hub.lock:
            if rid:
                s.output = rtde.Recipe(rid, names, types)
                f = min(freq, ctl.max_hz)
                k = max(1, int(math.floor(ctl.max_hz / f + 1e-9)))
                s.output_period_s = max(k / ctl.max_hz, ctl.hub.period_s)
            else:
                s.output = None
        if s.protocol == 2:
            s.conn.send_reply(rtde.encode_setup_reply(T.CONTROL_PACKAGE_SETUP_OUTPUTS, rid, types))
        else:
            s.conn.send_reply(rtde.encode_packet(T.CONTROL_PACKAGE_SETUP_OUTPUTS, ",".join(types).encode()))

    def _setup_inputs(self, s: RtdeSession, payload: bytes) -> None:
        ctl = self.ctl
        names = rtde.decode_setup_inputs(payload)
        with ctl.hub.lock:
            busy = set(ctl.fieldbus_registers)
            busy.update(n for n in names if n in self.owners and self.owners[n] is not s)
            rid_next = s.next_input_id if s.next_input_id <= 255 else 0
            rid, types = rtde.answer_setup(names, rtde.INPUT_FIELDS, rid_next, in_use=busy)
            if rid:
                s.inputs[rid] = rtde.Recipe(rid, names, types)
                s.next_input_id += 1
                for n in names:
                    self.owners[n] = s
        s.conn.send_reply(rtde.encode_setup_reply(rtde.PackageType.CONTROL_PACKAGE_SETUP_INPUTS, rid, types))

    def _apply_inputs(self, s: RtdeSession, payload: bytes) -> None:
        ctl = self.ctl
        if not payload:
            s.bad_inputs += 1
            return
        rec = s.inputs.get(payload[0])
        if rec is None:
            s.bad_inputs += 1
            return
        try:
            values = rec.decode(payload)
        except ValueError:
            s.bad_inputs += 1
            return
        with ctl.hub.lock:
            for name, v in values.items():
                m = _INT_IN.match(name)
                if m:
                    ctl.in_int[int(m.group(1))] = int(v)
                    continue
                m = _DOUBLE_IN.match(name)
                if m:
                    ctl.in_double[int(m.group(1))] = float(v)
                    continue
                m = _BIT_IN.match(name)
                if m:
                    b = 1 << int(m.group(1))
                    ctl.in_bits = (ctl.in_bits | b) if v else (ctl.in_bits & ~b)
                    continue
                if name == "input_bit_registers0_to_31":
                    ctl.in_bits = (ctl.in_bits & ~0xFFFFFFFF) | int(v)
                elif name == "input_bit_registers32_to_63":
                    ctl.in_bits = (ctl.in_bits & ~(0xFFFFFFFF << 32)) | (int(v) << 32)
                m = _TOOL_MODE_IN.get(name)
                if m is not None:
                    self._set_tool_mode(m, int(v))
            if ctl.watchdog_register in values:
                ctl.watchdog_last_t = ctl.hub.twin.time

    def _set_tool_mode(self, which: int, mode: int) -> None:
        """An input package sets a tool I/O mode (which: -1 = the output mode, 0/1 = digital output 0/1); a
        value outside the URScript range is ignored (and logged)."""
        ctl = self.ctl
        allowed = TOOL_OUTPUT_MODES if which < 0 else TOOL_DIGITAL_OUTPUT_MODES
        if mode not in allowed:
            ctl.log(f"RTDE input: tool mode {mode} for {'tool_output_mode' if which < 0 else which} ignored "
                    f"(allowed {sorted(allowed)})")
        elif which < 0:
            ctl.tool_output_mode = mode
        else:
            ctl.tool_digital_output_mode[which] = mode

    # ------------------------------------------------------------------ the output stream (hub lock held)
    def stream(self, t: float, values: dict[str, Any]) -> None:
        """Start the sessions whose START waits for this cycle; send this cycle's package to every started
        session whose period is due."""
        T = rtde.PackageType
        for s in self.sessions:
            if s.start_pending:
                s.start_pending = False
                s.started = True
                s.start_t = t
                s.next_send_t = t + s.output_period_s
                s.start_acked = s.conn.send_stream(rtde.encode_accepted(T.CONTROL_PACKAGE_START, True))
                s.start_done.set()
        for s in self.sessions:
            if not s.started or s.output is None or s.conn.closed:
                continue
            if t + 1e-9 < s.next_send_t:
                continue
            s.next_send_t = max(s.next_send_t + s.output_period_s, t + 0.5 * s.output_period_s)
            pkg = self._encode_output(s, values)
            if s.conn.send_stream(pkg):
                s.sent += 1
            else:
                s.dropped += 1

    def _encode_output(self, s: RtdeSession, values: dict[str, Any]) -> bytes:
        rec = s.output
        assert rec is not None
        seq = []
        for name, typ in zip(rec.names, rec.types, strict=True):
            v = values.get(name)
            if v is None:
                v = self._register_value(name, typ)
            seq.append(v)
        pkg = rec.encode(seq)
        if s.protocol == 1:  # v1 output packages carry no recipe id (URCL data_package.cpp)
            body = pkg[rtde.HEADER_SIZE + 1 :]
            pkg = rtde.encode_packet(rtde.PackageType.DATA_PACKAGE, body)
        return pkg

    def _register_value(self, name: str, typ: str) -> Any:
        ctl = self.ctl
        for rx, arr in ((_INT_OUT, ctl.out_int), (_DOUBLE_OUT, ctl.out_double),
                        (_INT_IN, ctl.in_int), (_DOUBLE_IN, ctl.in_double)):
            m = rx.match(name)
            if m:
                return arr[int(m.group(1))]
        m = _BIT_OUT.match(name)
        if m:
            return bool(ctl.out_bits >> int(m.group(1)) & 1)
        m = _BIT_IN.match(name)
        if m:
            return bool(ctl.in_bits >> int(m.group(1)) & 1)
        if name == "output_bit_registers0_to_31":
            return ctl.out_bits & 0xFFFFFFFF
        if name == "output_bit_registers32_to_63":
            return (ctl.out_bits >> 32) & 0xFFFFFFFF
        if name == "input_bit_registers0_to_31":
            return ctl.in_bits & 0xFFFFFFFF
        if name == "input_bit_registers32_to_63":
            return (ctl.in_bits >> 32) & 0xFFFFFFFF
        return _ZERO_BY_TYPE[typ]
