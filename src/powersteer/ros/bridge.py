"""The ROS 2 bridge: a :class:`~powersteer.session.channels.SideChannel` that publishes a run and takes goals in.

The 500 Hz loop stays local; the bridge reads the loop's cycles from a bounded drop-oldest
:class:`~powersteer.session.channels.Tap` in its own threads (one spins an rclpy executor for the services and the
goal subscription, one drains the tap every ``ros.poll_period_s`` and publishes), so a slow or absent subscriber
costs the loop one ``deque.append`` per cycle and never delays a command. rclpy is imported here only, when a
bridge starts (the ``powersteer[ros]`` extra).

Topics (relative to the namespace, ``--ros-namespace``, default ``/powersteer``)
--------------------------------------------------------------------------------
=================  ==============================  ==========  ============================================
topic              type                            frame_id    what (SI units, REP 103)
=================  ==============================  ==========  ============================================
``wrist/raw``      geometry_msgs/WrenchStamped     ft_sensor   each wrist sample as it arrived (not biased;
                                                               N, N·m, sensor axes and origin), at the
                                                               sensor's rate (log ``/wrist/raw``)
``hand/wrench``    geometry_msgs/WrenchStamped     grip        the hand's wrench after bias, gravity and
                                                               contact compensation, filtered (log
                                                               ``/control/command`` ``hand_wrench_base``)
``probe/contact``  geometry_msgs/WrenchStamped     probe_tip   the patient's force on the probe, filtered
                                                               (N; torque 0: a force at the tip; log
                                                               ``probe_force_base``)
``command/twist``  geometry_msgs/TwistStamped      base        the commanded TCP velocity (m/s, rad/s; the
                                                               linear part is the TCP point's, as speedL)
``tcp/pose``       geometry_msgs/PoseStamped       base        the TCP, which is the probe tip (m, unit
                                                               quaternion; log ``/robot/state``)
``grip/pose``      geometry_msgs/PoseStamped       base        the grip point (``frames.grip_point_tcp_m``),
                                                               base axes: the ``grip`` frame
``joint_states``   sensor_msgs/JointState          (empty)     the six joints (ur_description's names,
                                                               shoulder_pan_joint ... wrist_3_joint):
                                                               position rad, velocity rad/s, no effort (log
                                                               ``/robot/state`` ``joint_positions``,
                                                               ``joint_velocities``); when the robot source
                                                               has joints (the twin, a UR over RTDE)
``breathing/      std_msgs/Float64                —           the respiratory phase the contact-force hold
phase``                                                        estimates (fraction of a breathing cycle,
                                                               0 at end-exhale; NaN until estimated; log
                                                               ``/control/hold`` ``phase``); with
                                                               ``fixture.hold.mode = force`` only
``breathing/      std_msgs/Bool                   —           the respiratory gate: true in the estimated
gate``                                                         end-exhale window (log ``/control/hold``
                                                               ``gate``); with the force hold only
``messages``       std_msgs/String                 —           the operator's messages (transient local)
``/diagnostics``   diagnostic_msgs/DiagnosticArray —           state, faults, loop health (and, with the
                                                               force hold, the hold: target, force, phase,
                                                               gate): at ``ros.diagnostics_rate_hz`` and at
                                                               once on a change of state
=================  ==============================  ==========  ============================================

``hand/wrench``, ``probe/contact``, ``command/twist``, ``tcp/pose``, ``grip/pose``, ``joint_states`` and the
breathing topics go out every n-th cycle (n = ``control.rate_hz / ros.publish_rate_hz``); the raw wrist samples
at the sensor's own rate. ``std_msgs`` carries no header: a breathing message belongs to the cycle whose
``command/twist`` went out just before it (the same stamp; the diagnostics' ``hold`` status carries both, stamped).

Frames (REP 103 right-handed, REP 105 names in the UR driver's convention): ``base`` is the UR controller's base
frame (ur_description's ``base``: what RTDE's poses and speedL are in); ``ft_sensor`` the wrist sensor's frame;
``grip`` and ``probe_tip`` are base-aligned frames at the grip point and at the TCP (the probe tip): the
controller works in base axes, so its wrenches are published about those points without a rotation.
``joint_states`` leaves ``frame_id`` empty, as ros2_control's joint_state_broadcaster (ur_robot_driver's) does:
joint positions are in no frame.

The clock: ``header.stamp`` is the loop's own time of each datum (the sample's arrival, the state's arrival, the
cycle) on the world's clock, shifted to the epoch once when the bridge starts (``clock_offset_ns`` in the
diagnostics: ``stamp - clock_offset_ns`` is the log's ``t``). On hardware the loop's clock is ``time.monotonic``,
so stamps follow the system clock (sync the machines with NTP/PTP); the twin's clock is its simulation time
(``sim --realtime`` paces it to the wall clock, so stamps stay near the system time unless the machine falls
behind).

Services (``std_srvs/Trigger``), the same state machine as the keys (:class:`~powersteer.session.session.Requests`):
``stop`` (motion off at the next cycle; answers at once, never waits), ``arm`` (re-arm; refused while a fault is
latched or a rebias runs, the reason in the answer), ``rebias`` (the in-run rebias; answers once the loop took the
request, the result follows on ``messages``).

The goal (``--ros-goal``): ``goal/twist`` (geometry_msgs/TwistStamped, frame ``base`` or empty, TCP velocity)
is an assist added to the law's twist before the fixture and the safety limits
(:class:`~powersteer.session.goal.AssistInbox`): gated and capped exactly like the hand's command; a goal older
than ``ros.goal_timeout_s`` is stale and leaves the command. ``goal/pose`` (geometry_msgs/PoseStamped, frame
``base`` or empty: the TCP's target position, m, and orientation) becomes an assist twist toward it each cycle
(:class:`~powersteer.session.goal.PoseGoalLaw`: ``ros.pose_goal_gain_per_s`` on the position error, bounded by
``ros.pose_goal_max_speed_mps``; ``ros.pose_goal_angular_gain_per_s`` on the rotation error, bounded by
``ros.pose_goal_max_angular_speed_rps``) and takes the same path: the same inbox, staleness, gate and caps. The
newest goal of either kind is the one that counts.

QoS: publishers RELIABLE, KEEP_LAST ``ros.qos_depth``, VOLATILE (a best-effort or reliable subscriber both
match); ``messages`` TRANSIENT_LOCAL (a late subscriber gets the last ``ros.qos_depth``); the goal subscription
BEST_EFFORT, KEEP_LAST 1 (the newest goal only; a reliable or best-effort publisher both match), for both
goals.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from typing import TYPE_CHECKING, Any

from powersteer.config import Config
from powersteer.core.frames import rotvec_to_matrix
from powersteer.core.types import FAULT_REASONS, Reason
from powersteer.session.channels import SideChannelError, Snapshot, Tap
from powersteer.session.goal import AssistInbox, PoseGoalLaw, rotvec_to_quaternion
from powersteer.session.realtime import middleware_priority, thread_priority

if TYPE_CHECKING:
    from powersteer.session.session import Session

__all__ = ["RosBridge", "INSTALL_HINT", "FRAME_BASE", "FRAME_SENSOR", "FRAME_GRIP", "FRAME_PROBE_TIP",
           "rotvec_to_quaternion"]

INSTALL_HINT = ("the ROS 2 bridge needs the optional extra: pip install 'powersteer[ros]' (in a checkout: make ros), "
                "the ROS 2 Python wheels (ros-rclpy with Fast DDS and the message packages)")

FRAME_BASE = "base"
FRAME_SENSOR = "ft_sensor"
FRAME_GRIP = "grip"
FRAME_PROBE_TIP = "probe_tip"
_GOAL_FRAMES = ("", FRAME_BASE)
#: the contact-force hold's fields in the diagnostics' ``hold`` status (the log's ``/control/hold``)
_HOLD_DIAG_KEYS = ("holding", "in_contact", "lift_off", "target_n", "force_n", "phase", "gate")


def _dds_priority(cfg: Config) -> Any:
    """The block in which a node is created: DDS's own threads (discovery, transport), which inherit the creating
    thread's policy, at ``ros.dds_priority`` below ``run.realtime_priority`` (above normal load, below the loop and
    the devices), whatever this thread's policy."""
    return thread_priority(middleware_priority(cfg.run.realtime_priority, cfg.ros.dds_priority))


def _force_hold(snap: Snapshot) -> dict | None:
    """The cycle's contact-force hold state (the log's ``/control/hold``), None with the seed's pose hold."""
    hold = snap.hold
    return hold if hold is not None and hold.get("mode") == "force" else None


class _NotedTap(Tap):
    """A tap that also keeps the newest operator's message (a service's answer quotes it)."""

    def __init__(self, maxlen: int) -> None:
        super().__init__(maxlen)
        self.last_note: tuple[float, str] | None = None

    def note(self, t: float, text: str) -> None:
        super().note(t, text)
        self.last_note = (t, text)


class RosBridge:
    """The bridge: ``RosBridge(cfg, namespace="/powersteer", goal=False)``, handed to a driver as a side channel.

    ``goal``: subscribe to ``goal/twist`` and ``goal/pose`` (an external assist, see the module docstring). After
    :meth:`close`, :attr:`stats` holds the counts (published per topic, snapshots dropped, goals received and
    refused) and the newest goals' publish-to-receive latencies (``goal_latency_ns``: DDS source to receive
    timestamps).
    """

    def __init__(self, cfg: Config, *, namespace: str = "/powersteer", goal: bool = False,
                 node_name: str = "powersteer") -> None:
        self.cfg = cfg
        self.rp = cfg.ros
        self.namespace = namespace
        self.goal = goal
        self.node_name = node_name
        ratio = cfg.control.rate_hz / self.rp.publish_rate_hz
        self.every = int(round(ratio))
        if self.every < 1 or abs(ratio - self.every) > 1e-9:
            raise ValueError(f"ros.publish_rate_hz = {self.rp.publish_rate_hz:g} must divide control.rate_hz = "
                             f"{cfg.control.rate_hz:g} (every n-th cycle is published), e.g. "
                             f"{cfg.control.rate_hz / max(1, math.ceil(ratio)):g}")
        self.stats: dict[str, Any] = {}
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self._ctx: Any = None
        self._node: Any = None
        self._executor: Any = None
        self._session: Session | None = None
        self.offset_ns: int | None = None
        self.error: BaseException | None = None

    # ------------------------------------------------------------------ SideChannel
    def prepare(self) -> None:
        """Import rclpy and create the node, its publishers, services and subscriptions (no session needed).

        A wall-clock run calls this before it connects the robot: creating a node holds the interpreter for a
        while (DDS discovery set-up, type support), longer than a UR's 0.1 s watchdog allows between commands.
        """
        if self._node is not None:
            return
        try:
            import rclpy
            from rclpy.executors import SingleThreadedExecutor
        except ImportError as exc:
            raise SideChannelError(f"--ros: {INSTALL_HINT} ({exc})") from None
        self._tap = _NotedTap(self.rp.tap_snapshots)
        self._inbox = AssistInbox(self.rp.goal_timeout_s, PoseGoalLaw.from_config(self.rp)) if self.goal else None
        try:
            with _dds_priority(self.cfg):
                self._ctx = rclpy.Context()
                rclpy.init(context=self._ctx)
                self._node = rclpy.create_node(self.node_name, namespace=self.namespace, context=self._ctx)
                self._make_endpoints()
                self._executor = SingleThreadedExecutor(context=self._ctx)
                self._executor.add_node(self._node)
        except Exception as exc:  # rclpy raises its own types (RCLError, InvalidNamespaceException, ...)
            self._shutdown_ros()
            raise SideChannelError(f"--ros: the ROS 2 node could not start: {exc}") from None

    def start(self, session: Session) -> None:
        self.prepare()
        self._session = session
        self._requests = session.requests
        # the loop's clock -> the epoch: exact for a wall-clock run (time.monotonic), else (the twin's simulation
        # time, paced to the wall clock) taken at the first cycle the bridge sees
        self.offset_ns = (time.time_ns() - time.monotonic_ns()) if session.now is time.monotonic else None
        session.attach(self._tap)
        if self._inbox is not None:
            session.assist = self._inbox
        for name, target in (("ros-spin", self._spin), ("ros-publish", self._publish_loop)):
            th = threading.Thread(target=target, name=name, daemon=True)
            th.start()
            self._threads.append(th)

    def close(self) -> None:
        self._stop.set()
        s = self._session
        if s is not None and self._inbox is not None and s.assist is self._inbox:
            s.assist = None
            s.controller.assist_twist_base = None
        pub = [th for th in self._threads if th.name == "ros-publish"]
        for th in pub:
            th.join(timeout=2.0)
        try:
            self._publish_diagnostics(force_final=True)
        except Exception:  # noqa: BLE001 - close must not raise; the run's own shutdown matters more
            pass
        if self._executor is not None:
            try:
                self._executor.shutdown(timeout_sec=1.0)
            except Exception:  # noqa: BLE001
                pass
        for th in self._threads:
            if th not in pub:
                th.join(timeout=2.0)
        self._shutdown_ros()
        self.stats = {"published": dict(self._counts) if hasattr(self, "_counts") else {},
                      "dropped": self._tap.dropped if hasattr(self, "_tap") else 0,
                      "goals_received": self._inbox.received if getattr(self, "_inbox", None) else 0,
                      "goals_refused": self._goal_refused if hasattr(self, "_goal_refused") else 0,
                      "goal_latency_ns": list(getattr(self, "_goal_latency_ns", ()))}

    # ------------------------------------------------------------------ set-up
    def _make_endpoints(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool, Float64, String
        from std_srvs.srv import Trigger

        node, depth = self._node, self.rp.qos_depth
        state = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE)
        latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._msg = {"wrench": WrenchStamped, "twist": TwistStamped, "pose": PoseStamped, "string": String,
                     "diag": DiagnosticArray, "joints": JointState, "float": Float64, "bool": Bool}
        self._pub = {
            "wrist/raw": node.create_publisher(WrenchStamped, "wrist/raw", state),
            "hand/wrench": node.create_publisher(WrenchStamped, "hand/wrench", state),
            "probe/contact": node.create_publisher(WrenchStamped, "probe/contact", state),
            "command/twist": node.create_publisher(TwistStamped, "command/twist", state),
            "tcp/pose": node.create_publisher(PoseStamped, "tcp/pose", state),
            "grip/pose": node.create_publisher(PoseStamped, "grip/pose", state),
            "joint_states": node.create_publisher(JointState, "joint_states", state),
            "breathing/phase": node.create_publisher(Float64, "breathing/phase", state),
            "breathing/gate": node.create_publisher(Bool, "breathing/gate", state),
            "messages": node.create_publisher(String, "messages", latched),
            "/diagnostics": node.create_publisher(DiagnosticArray, "/diagnostics", state),
        }
        self._counts = dict.fromkeys(self._pub, 0)
        node.create_service(Trigger, "stop", self._srv_stop)
        node.create_service(Trigger, "arm", self._srv_arm)
        node.create_service(Trigger, "rebias", self._srv_rebias)
        self._goal_refused = 0
        self._goal_warned: set[str] = set()
        #: the newest goals' publish-to-receive latencies, ns (as many as the tap holds cycles: ros.tap_snapshots)
        self._goal_latency_ns: deque[int] = deque(maxlen=self.rp.tap_snapshots)
        if self._inbox is not None:
            goal_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                                  reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
            node.create_subscription(TwistStamped, "goal/twist", self._on_goal, goal_qos)
            node.create_subscription(PoseStamped, "goal/pose", self._on_pose_goal, goal_qos)
        gx, gy, gz = self.cfg.frames.grip_point_tcp_m
        self._grip_tcp = (float(gx), float(gy), float(gz))
        self._joint_names = list(UR_JOINT_NAMES)
        self._diag_period_s = 1.0 / self.rp.diagnostics_rate_hz
        self._diag_next_t: float | None = None
        self._diag_key: Any = None
        self._last_snap: Snapshot | None = None
        self._wrist_seq: int | None = None
        self._wall_rate = (time.monotonic(), 0)   # (wall time, cycle) at the last diagnostics
        self._cycle_rate_hz: float | None = None

    def _shutdown_ros(self) -> None:
        node, ctx = self._node, self._ctx
        self._node = self._ctx = None
        try:
            if node is not None:
                node.destroy_node()
        except Exception:  # noqa: BLE001
            pass
        try:
            if ctx is not None and ctx.ok():
                ctx.shutdown()
        except Exception:  # noqa: BLE001
            pass

    # ------------------------------------------------------------------ threads
    def _spin(self) -> None:
        ex = self._executor
        try:
            while not self._stop.is_set() and self._ctx is not None and self._ctx.ok():
                ex.spin_once(timeout_sec=0.1)
        except Exception as exc:  # noqa: BLE001 - shut down under us, or a callback's error: kept, not raised
            if not self._stop.is_set():
                self.error = exc

    def _publish_loop(self) -> None:
        period = self.rp.poll_period_s
        nxt = time.monotonic()
        try:
            while not self._stop.is_set():
                self._publish_pending()
                self._publish_notes()
                nxt += period
                d = nxt - time.monotonic()
                if d > 0:
                    self._stop.wait(d)
                else:
                    nxt = time.monotonic()
            self._publish_pending()
            self._publish_notes()
        except Exception as exc:  # noqa: BLE001 - the bridge stops publishing; the run goes on
            if not self._stop.is_set():
                self.error = exc

    # ------------------------------------------------------------------ publishing
    def _stamp(self, header: Any, t: float) -> None:
        ns = self.offset_ns + int(round(t * 1e9))
        header.stamp.sec, header.stamp.nanosec = divmod(ns, 1_000_000_000)

    def _publish_pending(self) -> None:
        snaps = self._tap.drain()
        if not snaps:
            return
        if self.offset_ns is None:
            self.offset_ns = time.time_ns() - int(round(snaps[-1].t * 1e9))
        every = self.every
        for snap in snaps:
            w = snap.wrist
            if w is not None and w.seq != self._wrist_seq:
                self._wrist_seq = w.seq
                self._pub_wrench("wrist/raw", w.t, FRAME_SENSOR, w.wrench_sensor.tolist())
            if snap.cycle % every == 0:
                self._publish_cycle(snap)
            self._last_snap = snap
            self._maybe_diagnostics(snap)

    def _publish_notes(self) -> None:
        for _t, text in self._tap.drain_notes():
            m = self._msg["string"]()
            m.data = text
            self._put("messages", m)

    def _put(self, topic: str, msg: Any) -> None:
        self._pub[topic].publish(msg)
        self._counts[topic] += 1

    def _pub_wrench(self, topic: str, t: float, frame: str, w: list[float]) -> None:
        m = self._msg["wrench"]()
        self._stamp(m.header, t)
        m.header.frame_id = frame
        f, tq = m.wrench.force, m.wrench.torque
        f.x, f.y, f.z, tq.x, tq.y, tq.z = (float(x) for x in w)
        self._put(topic, m)

    def _publish_cycle(self, snap: Snapshot) -> None:
        t, cmd = snap.t, snap.command
        self._pub_wrench("hand/wrench", t, FRAME_GRIP, cmd.hand_wrench_base.tolist())
        p = cmd.probe_force_base.tolist()
        self._pub_wrench("probe/contact", t, FRAME_PROBE_TIP, [p[0], p[1], p[2], 0.0, 0.0, 0.0])
        m = self._msg["twist"]()
        self._stamp(m.header, t)
        m.header.frame_id = FRAME_BASE
        v = cmd.twist_list()
        lin, ang = m.twist.linear, m.twist.angular
        lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = (float(x) for x in v)
        self._put("command/twist", m)
        st = snap.state
        if st is not None:
            x, y, z, rx, ry, rz = st.tcp_pose.tolist()
            self._pub_pose("tcp/pose", st.t, (x, y, z), rotvec_to_quaternion(rx, ry, rz))
            R = rotvec_to_matrix(st.tcp_pose[3:6])
            gx, gy, gz = self._grip_tcp
            g = (x + R[0, 0] * gx + R[0, 1] * gy + R[0, 2] * gz,
                 y + R[1, 0] * gx + R[1, 1] * gy + R[1, 2] * gz,
                 z + R[2, 0] * gx + R[2, 1] * gy + R[2, 2] * gz)
            self._pub_pose("grip/pose", st.t, g, (0.0, 0.0, 0.0, 1.0))
            q = st.joint_positions
            if q is not None:
                js = self._msg["joints"]()
                self._stamp(js.header, st.t)
                js.name = self._joint_names
                js.position = [float(a) for a in q]
                qd = st.joint_velocities
                if qd is not None:
                    js.velocity = [float(a) for a in qd]
                self._put("joint_states", js)
        hold = _force_hold(snap)
        if hold is not None:
            ph = self._msg["float"]()
            ph.data = float(hold["phase"])
            self._put("breathing/phase", ph)
            g = self._msg["bool"]()
            g.data = bool(hold["gate"])
            self._put("breathing/gate", g)

    def _pub_pose(self, topic: str, t: float, pos: tuple, quat: tuple) -> None:
        m = self._msg["pose"]()
        self._stamp(m.header, t)
        m.header.frame_id = FRAME_BASE
        p, q = m.pose.position, m.pose.orientation
        p.x, p.y, p.z = (float(a) for a in pos)
        q.x, q.y, q.z, q.w = (float(a) for a in quat)
        self._put(topic, m)

    # ------------------------------------------------------------------ diagnostics
    def _maybe_diagnostics(self, snap: Snapshot) -> None:
        faults = tuple(sorted(r.value for r in snap.command.reasons if r in FAULT_REASONS))
        key = (snap.armed, snap.rebiasing, snap.latched, faults)
        due = self._diag_next_t is None or snap.t >= self._diag_next_t
        if key != self._diag_key or due:
            self._diag_key = key
            if due:
                self._diag_next_t = snap.t + self._diag_period_s
                now, c0 = time.monotonic(), self._wall_rate
                if now > c0[0] and snap.cycle > c0[1]:
                    self._cycle_rate_hz = (snap.cycle - c0[1]) / (now - c0[0])
                self._wall_rate = (now, snap.cycle)
            self._publish_diagnostics(snap=snap)

    def _publish_diagnostics(self, snap: Snapshot | None = None, force_final: bool = False) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        if self._node is None or self.offset_ns is None:
            return
        snap = snap if snap is not None else self._last_snap
        if snap is None:
            return
        arr = self._msg["diag"]()
        self._stamp(arr.header, snap.t)
        hw = self.namespace.strip("/") or "powersteer"

        def status(name: str, level: int, message: str, values: dict[str, Any]) -> Any:
            s = DiagnosticStatus()
            s.name, s.hardware_id, s.message = f"{hw}: {name}", hw, message
            s.level = bytes([level])
            s.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
            return s

        ok, warn, err = 0, 1, 2
        if force_final:
            state_level, state_msg = warn, "run ended"
        elif snap.latched:
            state_level, state_msg = err, "fault latched: motion off until re-armed"
        elif snap.rebiasing:
            state_level, state_msg = warn, "rebiasing: hands off"
        elif snap.armed:
            state_level, state_msg = ok, "armed: hand guiding on"
        else:
            state_level, state_msg = warn, "not armed: motion off"
        reasons = [r.value for r in snap.command.reasons]
        faults = [r for r in reasons if Reason(r) in FAULT_REASONS]
        inbox = self._inbox
        loop_values = {
            "cycle": snap.cycle, "t_loop_s": f"{snap.t:.6f}",
            "cycle_rate_hz": f"{self._cycle_rate_hz:.1f}" if self._cycle_rate_hz is not None else "",
            "control_rate_hz": f"{self.cfg.control.rate_hz:g}", "publish_rate_hz": f"{self.rp.publish_rate_hz:g}",
            "snapshots_dropped": self._tap.dropped, "clock_offset_ns": self.offset_ns,
            "goal": ("off" if inbox is None else ("active" if inbox.active else "idle")),
            "goals_received": inbox.received if inbox is not None else 0,
            "goals_refused": (inbox.refused if inbox is not None else 0) + self._goal_refused,
        }
        loop_level = warn if self._tap.dropped else ok
        arr.status = [
            status("state", state_level, state_msg,
                   {"armed": snap.armed, "rebiasing": snap.rebiasing, "latched": snap.latched}),
            status("faults", err if faults else ok, ", ".join(faults) if faults else "no fault",
                   {"faults": ",".join(faults), "reasons": ",".join(reasons)}),
            status("loop", loop_level, "snapshots dropped" if self._tap.dropped else "ok", loop_values),
        ]
        hold = _force_hold(snap)
        if hold is not None:
            arr.status.append(status("hold", ok, "holding the contact force" if hold["holding"] else "not holding",
                                     {k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in hold.items()
                                      if k in _HOLD_DIAG_KEYS}))
        self._put("/diagnostics", arr)

    # ------------------------------------------------------------------ services and the goal
    def _srv_stop(self, request: Any, response: Any) -> Any:
        # a stop must not wait for anything: asked, and answered at once (the loop disarms at its next cycle;
        # the diagnostics show it)
        self._requests.stop_now()
        response.success = True
        response.message = "stop requested: motion off at the next cycle; arm to guide again"
        return response

    def _srv_arm(self, request: Any, response: Any) -> Any:
        ok = self._requests.ask("rearm", self.rp.service_timeout_s)
        response.success = ok
        if ok:
            response.message = "re-armed: hand guiding on"
        else:
            note = self._tap.last_note
            response.message = note[1] if note is not None else (
                f"no answer from the loop within {self.rp.service_timeout_s:g} s (ros.service_timeout_s)")
        return response

    def _srv_rebias(self, request: Any, response: Any) -> Any:
        req = self._requests
        gen = req.gen["rebias"]
        req.rebias.set()
        deadline = time.monotonic() + self.rp.service_timeout_s
        while req.rebias.is_set() and req.gen["rebias"] == gen and time.monotonic() < deadline:
            time.sleep(0.5 * self.cfg.control.period_s)
        if req.gen["rebias"] != gen and not req.result["rebias"]:
            response.success = False
            response.message = req.rebias_message or "rebias refused"
        elif req.rebias.is_set():
            req.rebias.clear()
            response.success = False
            response.message = (f"the loop did not take the request within {self.rp.service_timeout_s:g} s "
                                "(ros.service_timeout_s): not armed yet, or the run has ended")
        else:
            response.success = True
            response.message = "rebias started: hands off the tool; the result follows on messages"
        return response

    def _refuse_goal(self, topic: str, why: str) -> None:
        """A goal not taken: counted; the operator told once per topic and reason."""
        self._goal_refused += 1
        key = f"{topic}: {why[:40]}"
        if key not in self._goal_warned:
            self._goal_warned.add(key)
            self._requests.notes.append(f"ros: {topic} {why}")

    def _goal_arrived(self, info: Any) -> None:
        """The goal's transport latency (the DDS source timestamp to this process's receive timestamp, ns)."""
        try:
            self._goal_latency_ns.append(int(info["received_timestamp"]) - int(info["source_timestamp"]))
        except (KeyError, TypeError, ValueError):   # a middleware that gives no timestamps
            pass

    def _on_goal(self, msg: Any, info: Any) -> None:
        self._goal_arrived(info)
        if msg.header.frame_id not in _GOAL_FRAMES:
            self._refuse_goal("goal/twist", f"in frame {msg.header.frame_id!r} ignored: send it in {FRAME_BASE!r} "
                              "(the robot's base frame, TCP velocity)")
            return
        lin, ang = msg.twist.linear, msg.twist.angular
        self._inbox.put((lin.x, lin.y, lin.z, ang.x, ang.y, ang.z))

    def _on_pose_goal(self, msg: Any, info: Any) -> None:
        self._goal_arrived(info)
        if msg.header.frame_id not in _GOAL_FRAMES:
            self._refuse_goal("goal/pose", f"in frame {msg.header.frame_id!r} ignored: send it in {FRAME_BASE!r} "
                              "(the robot's base frame: the TCP's target position and orientation)")
            return
        p, o = msg.pose.position, msg.pose.orientation
        if not self._inbox.put_pose((p.x, p.y, p.z), (o.x, o.y, o.z, o.w)):
            # the inbox counted it (goals_refused in the diagnostics); say why once
            key = "goal/pose: not finite"
            if key not in self._goal_warned:
                self._goal_warned.add(key)
                self._requests.notes.append(
                    "ros: goal/pose ignored: the position and the orientation must be finite numbers and the "
                    "quaternion non-zero (x, y, z, w; it is normalised)")


#: the UR5's joints, as ur_description names them (ur_robot_driver publishes them on joint_states)
UR_JOINT_NAMES = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
                  "wrist_3_joint")


class TwinStatePublisher:
    """``powersteer emulate --ros``: the emulated bench's robot on ROS 2, as a UR driver would show it.

    The bench runs no control loop of its own (``powersteer run`` does, and ``run --ros`` publishes it); this
    publishes the twin behind the emulators: ``NS/joint_states`` (``sensor_msgs/JointState``: the six joints'
    positions in rad and velocities in rad/s, named as ur_description does) and ``NS/tcp/pose``
    (``geometry_msgs/PoseStamped`` in ``base``: the TCP, the probe tip), every n-th twin cycle
    (``ros.publish_rate_hz``). The twin's thread copies them into a bounded drop-oldest buffer after its cycle
    (``TwinHub.on_tick``); a thread of this publisher drains it. Stamps: the twin's simulation time shifted to the
    epoch at the first cycle seen.
    """

    def __init__(self, cfg: Config, *, namespace: str = "/powersteer") -> None:
        self.cfg, self.rp, self.namespace = cfg, cfg.ros, namespace
        ratio = cfg.control.rate_hz / self.rp.publish_rate_hz
        self.every = max(1, int(round(ratio)))
        self._buf: Any = deque(maxlen=self.rp.tap_snapshots)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ctx: Any = None
        self._node: Any = None
        self._n = 0
        self.offset_ns: int | None = None
        self.published = 0
        self.error: BaseException | None = None

    def start(self, hub: Any) -> None:
        """Publish ``hub``'s twin (a :class:`~powersteer.emulators.hub.TwinHub`); raises SideChannelError."""
        try:
            import rclpy
            from geometry_msgs.msg import PoseStamped
            from sensor_msgs.msg import JointState
        except ImportError as exc:
            raise SideChannelError(f"--ros: {INSTALL_HINT} ({exc})") from None
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        try:
            with _dds_priority(self.cfg):   # below the emulated devices' real-time threads
                self._ctx = rclpy.Context()
                rclpy.init(context=self._ctx)
                self._node = rclpy.create_node("powersteer_emulate", namespace=self.namespace, context=self._ctx)
                qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.rp.qos_depth,
                                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
                self._pub_js = self._node.create_publisher(JointState, "joint_states", qos)
                self._pub_pose = self._node.create_publisher(PoseStamped, "tcp/pose", qos)
        except Exception as exc:  # noqa: BLE001 - rclpy's own error types
            self.close()
            raise SideChannelError(f"--ros: the ROS 2 node could not start: {exc}") from None
        self._types = (JointState, PoseStamped)
        twin = hub.twin
        buf, every = self._buf, self.every

        def on_tick(t: float) -> None:   # the twin's thread, under the hub's lock: copies only
            self._n += 1
            if self._n % every == 0:
                buf.append((t, twin.joint_positions(), twin.joint_velocities(), twin.robot_state().tcp_pose.copy()))

        hub.on_tick(on_tick)
        self._thread = threading.Thread(target=self._run, name="ros-emulate-publish", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        JointState, PoseStamped = self._types
        try:
            while not self._stop.wait(self.rp.poll_period_s):
                while self._buf:
                    t, q, qd, pose = self._buf.popleft()
                    if self.offset_ns is None:
                        self.offset_ns = time.time_ns() - int(round(t * 1e9))
                    sec, nsec = divmod(self.offset_ns + int(round(t * 1e9)), 1_000_000_000)
                    js = JointState()
                    js.header.stamp.sec, js.header.stamp.nanosec = sec, nsec
                    js.name = list(UR_JOINT_NAMES)
                    js.position = [float(x) for x in q]
                    js.velocity = [float(x) for x in qd]
                    self._pub_js.publish(js)
                    ps = PoseStamped()
                    ps.header.stamp.sec, ps.header.stamp.nanosec = sec, nsec
                    ps.header.frame_id = FRAME_BASE
                    x, y, z, rx, ry, rz = (float(a) for a in pose)
                    ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = x, y, z
                    o = ps.pose.orientation
                    o.x, o.y, o.z, o.w = rotvec_to_quaternion(rx, ry, rz)
                    self._pub_pose.publish(ps)
                    self.published += 1
        except Exception as exc:  # noqa: BLE001 - publishing stops; the bench goes on
            if not self._stop.is_set():
                self.error = exc

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        node, ctx = self._node, self._ctx
        self._node = self._ctx = None
        try:
            if node is not None:
                node.destroy_node()
            if ctx is not None and ctx.ok():
                ctx.shutdown()
        except Exception:  # noqa: BLE001 - close must not raise
            pass
