"""The ROS 2 bridge with the real rclpy, between two processes on loopback.

``powersteer sim --realtime --ros --ros-goal`` runs as a child process (its own ROS 2 domain, discovery limited to
localhost, logs in a temporary folder); this process subscribes to every topic with an rclpy node of its own and
calls the services. One run serves every check (module fixture), in phases after the twin has armed:

1. listen: each topic's type, frame id and rate (receive times, within 5 % of the nominal rate);
2. the goal: an assist twist of 0.4 m/s along +x (above the 0.25 m/s speed cap) for 0.5 s, then silence;
3. the pose target: 5 cm along -x of the TCP (its orientation kept) for 1.2 s, then silence; then a far target
   (20 cm along +y) for 0.1 s only, then silence (stale while the command is at the cap). The run's pose law is
   stiffer than the default (``ros.pose_goal_gain_per_s`` 8 /s, ``ros.pose_goal_max_speed_mps`` 0.5 m/s), so a
   5 cm error asks for 0.4 m/s and the safety supervisor's cap is what limits it;
4. the services: stop, arm, rebias, each timed from the call to its answer.

After the run, the published values are compared with the run's MCAP log (header stamps map to the log's ``t``
through ``clock_offset_ns`` in the diagnostics).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy", reason="the ROS 2 extra (make ros) is not installed")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Bool, Float64, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from powersteer.config import Config  # noqa: E402
from powersteer.record import TOPIC_COMMAND, TOPIC_ROBOT_STATE, TOPIC_WRIST_RAW, read_log  # noqa: E402
from powersteer.session.realtime import normal_priority  # noqa: E402

pytestmark = pytest.mark.realtime

ROOT = Path(__file__).resolve().parents[1]
NS = "/ps_test"
CFG = Config()
PERIOD = CFG.control.period_s
TOPICS = {  # topic -> (type, frame id, nominal rate Hz)
    "wrist/raw": (WrenchStamped, "ft_sensor", CFG.sensors.wrist_rate_hz),
    "hand/wrench": (WrenchStamped, "grip", CFG.ros.publish_rate_hz),
    "probe/contact": (WrenchStamped, "probe_tip", CFG.ros.publish_rate_hz),
    "command/twist": (TwistStamped, "base", CFG.ros.publish_rate_hz),
    "tcp/pose": (PoseStamped, "base", CFG.ros.publish_rate_hz),
    "grip/pose": (PoseStamped, "base", CFG.ros.publish_rate_hz),
    "joint_states": (JointState, "", CFG.ros.publish_rate_hz),
}
UR_JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
             "wrist_3_joint"]
LISTEN_S = 3.0
GOAL_V = 0.4          # m/s along +x, above safety.max_linear_speed_mps (0.25)
GOAL_S = 0.5
GOAL_RATE_HZ = 100.0
#: the goal's time-out in this run: longer than the default, so that this process's goal stream, sent on the wall
#: clock, is not judged stale on the twin's clock while a loaded machine makes the twin catch up in bursts
GOAL_TIMEOUT_S = 0.3
#: the pose target's law in this run (see the module docstring) and its phases
POSE_GAIN, POSE_VMAX = 8.0, 0.5
POSE_STEP_M = (-0.05, 0.0, 0.0)
POSE_S = 1.2
POSE_FAR_M = (0.0, 0.2, 0.0)
POSE_BURST_S = 0.1
#: how close the TCP must come to the 5 cm target: the P law's steady-state error is the rest of the command (the
#: hands-off law, at most HANDS_OFF_MAX_MPS, asserted in the listen window) over the gain, 0.125 mm at most; what
#: is left of the approach after POSE_S is microns (the error leaves the cap at 0.25 / 8 = 31 mm and decays as
#: exp(-8 t) for ~1 s: 10 um); a twin that falls behind real time shortens the stream on the loop's clock, hence
#: the margin
POSE_TOL_M = 0.5e-3
HANDS_OFF_MAX_MPS = 1e-3


def _ros_env(tmp: Path) -> dict[str, str]:
    """This test run's ROS 2 domain (from the process id), discovery on localhost only, logs in ``tmp``."""
    return {"ROS_DOMAIN_ID": str(10 + os.getpid() % 90), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "ROS_LOG_DIR": str(tmp / "roslog")}


def _env(tmp: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(_ros_env(tmp), PYTHONPATH=str(ROOT / "src") + os.pathsep + env.get("PYTHONPATH", ""))
    return env


class Listener:
    """This process's node: every topic recorded as (receive time, message), the services' clients, a goal
    publisher."""

    def __init__(self, topics: dict | None = None) -> None:
        # a lab's node on another machine: at normal priority (its DDS threads and its spin thread), not at the
        # real-time priority pytest runs these tests at (tests/conftest.py), where its callbacks would take the
        # cores from the run's real-time threads
        with normal_priority():
            self._start(TOPICS if topics is None else topics)

    def _start(self, topics: dict) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("ps_test_listener", context=self.ctx)
        self.got: dict[str, list] = {t: [] for t in [*topics, "/diagnostics", "messages"]}
        self.lock = threading.Lock()
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        for topic, (typ, _f, _r) in topics.items():
            self.node.create_subscription(typ, f"{NS}/{topic}", self._cb(topic), qos)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._cb("/diagnostics"), qos)
        self.node.create_subscription(String, f"{NS}/messages", self._cb("messages"), qos)
        self.clients = {s: self.node.create_client(Trigger, f"{NS}/{s}") for s in ("stop", "arm", "rebias")}
        self.goal = self.node.create_publisher(TwistStamped, f"{NS}/goal/twist", 10)
        self.pose_goal = self.node.create_publisher(PoseStamped, f"{NS}/goal/pose", 10)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.run = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _cb(self, topic: str):
        lst = self.got[topic]

        def cb(msg) -> None:  # noqa: ANN001
            lst.append((time.time(), msg))
        return cb

    def _spin(self) -> None:
        while self.run and self.ctx.ok():
            self.ex.spin_once(timeout_sec=0.05)

    def diag(self, name: str) -> list[tuple[float, dict[str, str], str]]:
        out = []
        for tr, arr in list(self.got["/diagnostics"]):
            for s in arr.status:
                if s.name.endswith(": " + name):
                    out.append((tr, {kv.key: kv.value for kv in s.values}, s.message))
        return out

    def loop_now(self) -> float:
        """The newest cycle this process has heard of, on the run's clock (the twin's time; it can fall behind the
        wall clock on a loaded machine, so wall times are not mapped to it)."""
        _tr, m = self.got["command/twist"][-1]
        return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec

    def call(self, srv: str) -> tuple[float, float, object]:
        """Call a Trigger: (the wall time of the call; the wall time to the answer, s; the answer)."""
        cl = self.clients[srv]
        assert cl.wait_for_service(timeout_sec=5.0), f"service {NS}/{srv} not found"
        done = threading.Event()
        t_wall = time.time()
        t0 = time.perf_counter()
        fut = cl.call_async(Trigger.Request())
        fut.add_done_callback(lambda _f: done.set())
        assert done.wait(5.0), f"{srv}: no answer in 5 s"
        return t_wall, time.perf_counter() - t0, fut.result()

    def close(self) -> None:
        self.run = False
        self.thread.join(timeout=2.0)
        self.ex.shutdown()
        self.node.destroy_node()
        self.ctx.shutdown()


def _stream(L: Listener, make, seconds: float) -> tuple[list[float], int]:  # noqa: ANN001
    """Publish ``make()`` (a message with its header's frame id set) at GOAL_RATE_HZ for ``seconds`` of the wall
    clock; returns the send times and the newest cycle heard of before the last one went out (the loop's clock,
    ns: the loop takes the last goal later)."""
    times: list[float] = []
    n = int(round(seconds * GOAL_RATE_HZ))
    last_loop_ns = 0
    t_next = time.perf_counter()
    for i in range(n):
        if i == n - 1:
            last_loop_ns = L.loop_now()
        m = make()
        m.header.stamp = L.node.get_clock().now().to_msg()
        (L.goal if isinstance(m, TwistStamped) else L.pose_goal).publish(m)
        times.append(time.time())
        t_next += 1.0 / GOAL_RATE_HZ
        time.sleep(max(0.0, t_next - time.perf_counter()))
    return times, last_loop_ns


def _pose_msg(p, q) -> PoseStamped:  # noqa: ANN001
    m = PoseStamped()
    m.header.frame_id = "base"
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(a) for a in p)
    o = m.pose.orientation
    o.x, o.y, o.z, o.w = (float(a) for a in q)
    return m


def _wait(pred, timeout: float, what: str) -> None:  # noqa: ANN001
    t_end = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < t_end, f"timed out waiting for {what}"
        time.sleep(0.01)


def _end(proc, listener: Listener, mp: pytest.MonkeyPatch) -> None:  # noqa: ANN001
    """After a run: the child killed if it still runs, this process's node closed, the environment restored."""
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    time.sleep(0.2)
    listener.close()
    mp.undo()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ros")
    out = tmp / "sim"
    mp = pytest.MonkeyPatch()
    for k, v in _ros_env(tmp).items():   # this process's node joins the same domain
        mp.setenv(k, v)
    L = Listener()
    proc = subprocess.Popen(
        [sys.executable, "-m", "powersteer.cli", "sim", "--scenario", "static", "--realtime", "--ros", "--ros-goal",
         "--ros-namespace", NS, "--seconds", "12", "--set", "bias.samples=100",
         "--set", f"ros.goal_timeout_s={GOAL_TIMEOUT_S}", "--set", f"ros.pose_goal_gain_per_s={POSE_GAIN}",
         "--set", f"ros.pose_goal_max_speed_mps={POSE_VMAX}", "--out", str(out), "--no-plots",
         "--json"], env=_env(tmp), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    res: dict = {"listener": L, "out": out}
    try:
        _wait(lambda: any(v.get("armed") == "True" for _t, v, _m in L.diag("state")) or proc.poll() is not None,
              90.0, "the run to arm")
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        time.sleep(0.3)   # the first cycles after arming
        L.call("arm")     # a first call, untimed: the service's reply path is matched on first use (armed: a no-op)
        # 1. listen
        res["listen"] = (time.time(), time.time() + LISTEN_S)
        time.sleep(LISTEN_S)
        # 2. the goal
        def twist() -> TwistStamped:
            m = TwistStamped()
            m.header.frame_id = "base"
            m.twist.linear.x = GOAL_V
            return m

        res["goal_times"], res["goal_last_loop_ns"] = _stream(L, twist, GOAL_S)
        time.sleep(GOAL_TIMEOUT_S + 0.5)   # stale, ramped down, still
        # 3. the pose target: POSE_STEP_M from the TCP heard last, its orientation kept
        _tr, m0 = L.got["tcp/pose"][-1]
        p0, o0 = m0.pose.position, m0.pose.orientation
        quat = (o0.x, o0.y, o0.z, o0.w)
        target = tuple(a + d for a, d in zip((p0.x, p0.y, p0.z), POSE_STEP_M, strict=True))
        res["pose_target"], res["pose_quat"] = target, quat
        res["pose_times"], _ = _stream(L, lambda: _pose_msg(target, quat), POSE_S)
        time.sleep(GOAL_TIMEOUT_S + 0.3)   # stale; the TCP stays at the target
        _tr, m1 = L.got["tcp/pose"][-1]
        p1 = m1.pose.position
        far = tuple(a + d for a, d in zip((p1.x, p1.y, p1.z), POSE_FAR_M, strict=True))
        res["far_times"], res["far_last_loop_ns"] = _stream(L, lambda: _pose_msg(far, quat), POSE_BURST_S)
        time.sleep(GOAL_TIMEOUT_S + 0.5)   # stale at the cap, ramped down, still
        # 4. the services
        res["stop"] = L.call("stop")
        time.sleep(0.2)
        res["arm"] = L.call("arm")
        time.sleep(0.3)
        res["rebias"] = L.call("rebias")
        stdout, stderr = proc.communicate(timeout=120.0)
        res["rc"], res["stderr"] = proc.returncode, stderr
    finally:
        _end(proc, L, mp)
    assert res["rc"] == 0, res["stderr"][-3000:]
    res["log"] = read_log(out / "log.mcap")
    offsets = {v["clock_offset_ns"] for _t, v, _m in L.diag("loop")}
    assert len(offsets) == 1, offsets
    res["offset_ns"] = int(offsets.pop())
    return res


def _t_log(res, stamp) -> float:  # noqa: ANN001
    return (stamp.sec * 1_000_000_000 + stamp.nanosec - res["offset_ns"]) / 1e9


def test_every_topic_arrives_with_its_type_frame_and_rate(run):
    L, (w0, w1) = run["listener"], run["listen"]
    # the twin's pace in the window (its clock's seconds per wall second): on a loaded machine the real-time twin
    # can fall behind the wall clock, and every topic's rate with it
    ref = [(t, _t_log(run, m.header.stamp)) for t, m in L.got["command/twist"] if w0 <= t <= w1]
    pace = (ref[-1][1] - ref[0][1]) / (ref[-1][0] - ref[0][0])
    print(f"the twin's pace in the {LISTEN_S:g} s window: {pace:.3f} of real time")
    for topic, (typ, frame, rate) in TOPICS.items():
        got = L.got[topic]
        assert got, f"{topic}: nothing received"
        assert all(isinstance(m, typ) for _t, m in got), topic
        assert {m.header.frame_id for _t, m in got} == {frame}, topic
        tr = np.array([t for t, _m in got if w0 <= t <= w1])
        measured = (len(tr) - 1) / (tr[-1] - tr[0])
        print(f"{topic}: {measured:.2f} Hz received (nominal {rate:g} Hz, x pace {rate * pace:.2f} Hz), "
              f"{len(tr)} messages in {LISTEN_S:g} s")
        assert abs(measured / (rate * pace) - 1.0) <= 0.05, f"{topic}: {measured:.2f} Hz, nominal {rate:g} Hz"
        if abs(pace - 1.0) <= 0.01:   # the twin kept real time: the nominal rate on the wall clock
            assert abs(measured / rate - 1.0) <= 0.05, f"{topic}: {measured:.2f} Hz, nominal {rate:g} Hz"
        # on the loop's clock: the stamps step by the nominal period, none lost
        st = np.array([_t_log(run, m.header.stamp) for t, m in got if w0 <= t <= w1])
        assert np.median(np.diff(st)) == pytest.approx(1.0 / rate, rel=1e-3), topic
        assert np.max(np.diff(st)) < 1.5 / rate, f"{topic}: a message lost"
    diag = L.got["/diagnostics"]
    assert diag and all(isinstance(m, DiagnosticArray) for _t, m in diag)
    names = {s.name for _t, m in diag for s in m.status}
    assert names == {f"{NS.strip('/')}: {n}" for n in ("state", "faults", "loop")}
    # the periodic diagnostics at ros.diagnostics_rate_hz (plus those on a change of state)
    periodic = [t for t in (t for t, _v, _m in L.diag("loop")) if w0 <= t <= w1]
    assert len(periodic) >= math.floor(LISTEN_S * pace * CFG.ros.diagnostics_rate_hz) - 1
    assert L.got["messages"] and all(isinstance(m, String) for _t, m in L.got["messages"])


def test_values_equal_the_log(run):
    log, L = run["log"], run["listener"]
    cmd, st, raw = log[TOPIC_COMMAND], log[TOPIC_ROBOT_STATE], log[TOPIC_WRIST_RAW]

    def row(table, t: float) -> int:
        i = int(np.argmin(np.abs(table.t - t)))
        assert abs(table.t[i] - t) < 1e-6, f"no log row at t={t}"
        return i

    n = 0
    for _tr, m in L.got["hand/wrench"]:
        i = row(cmd, _t_log(run, m.header.stamp))
        f, q = m.wrench.force, m.wrench.torque
        assert [f.x, f.y, f.z, q.x, q.y, q.z] == cmd["hand_wrench_base"][i].tolist()
        n += 1
    for _tr, m in L.got["probe/contact"]:
        i = row(cmd, _t_log(run, m.header.stamp))
        f, q = m.wrench.force, m.wrench.torque
        assert [f.x, f.y, f.z] == cmd["probe_force_base"][i].tolist() and (q.x, q.y, q.z) == (0.0, 0.0, 0.0)
    for _tr, m in L.got["command/twist"]:
        i = row(cmd, _t_log(run, m.header.stamp))
        a, b = m.twist.linear, m.twist.angular
        assert [a.x, a.y, a.z, b.x, b.y, b.z] == cmd["twist"][i].tolist()
    for _tr, m in L.got["wrist/raw"]:
        i = row(raw, _t_log(run, m.header.stamp))
        f, q = m.wrench.force, m.wrench.torque
        assert [f.x, f.y, f.z, q.x, q.y, q.z] == raw["wrench_sensor"][i].tolist()
    for _tr, m in L.got["tcp/pose"]:
        i = row(st, _t_log(run, m.header.stamp))
        p, o = m.pose.position, m.pose.orientation
        pose = st["tcp_pose"][i]
        assert [p.x, p.y, p.z] == pose[:3].tolist()
        # the quaternion is the pose's rotation vector: angle and axis
        rv = pose[3:6]
        ang = float(np.linalg.norm(rv))
        assert math.hypot(o.x, o.y, o.z, o.w) == pytest.approx(1.0, abs=1e-12)
        assert 2.0 * math.atan2(math.hypot(o.x, o.y, o.z), o.w) == pytest.approx(ang, abs=1e-12)
        assert np.allclose(np.array([o.x, o.y, o.z]) / math.sin(ang / 2), rv / ang, atol=1e-12)
    assert n >= LISTEN_S * CFG.ros.publish_rate_hz
    k = 0
    for _tr, m in L.got["joint_states"]:
        i = row(st, _t_log(run, m.header.stamp))
        assert list(m.name) == UR_JOINTS
        assert list(m.position) == st["joint_positions"][i].tolist()
        assert list(m.velocity) == st["joint_velocities"][i].tolist()
        assert len(m.effort) == 0
        k += 1
    assert k >= LISTEN_S * CFG.ros.publish_rate_hz


def test_the_joint_velocities_are_the_positions_rate(run):
    """The log's (and so the topic's) joint velocities are the time derivative of its joint positions, rad/s:
    over the twist goal's motion (the arm's joints turn by tenths of a radian), the velocities integrated over
    the loop's time (trapezoids, 2 ms) give the positions' change, within 1 % of the largest turn."""
    st = run["log"][TOPIC_ROBOT_STATE]
    on, stale = _goal_events(run["log"], "twist")
    sel = np.flatnonzero((st.t > on - 0.05) & (st.t < stale + 0.3))
    q, qd, t = st["joint_positions"][sel], st["joint_velocities"][sel], st.t[sel]
    integral = np.vstack([np.zeros(6), np.cumsum(0.5 * (qd[1:] + qd[:-1]) * np.diff(t)[:, None], axis=0)])
    turned = np.max(np.abs(q - q[0]))
    diff = np.max(np.abs((q - q[0]) - integral))
    print(f"joints turned by up to {turned:.3f} rad (|qd| up to {np.max(np.abs(qd)):.3f} rad/s); the integrated "
          f"velocities differ from the positions by {diff:.2e} rad at most")
    assert turned > 0.05
    assert diff < 0.01 * turned


def _goal_events(log, kind: str, nth: int = 0) -> tuple[float, float]:  # noqa: ANN001
    """The loop's times of the ``nth`` "goal on" event of ``kind`` ("twist", "pose target") and of the stale event
    that ends it."""
    events = log["/events"]
    texts = list(events["text"])
    ons = [events.t[i] for i, s in enumerate(texts) if s == f"assist: external goal on ({kind})"]
    assert len(ons) > nth, texts
    t_on = ons[nth]
    stale = [events.t[i] for i, s in enumerate(texts) if s.startswith("assist: goal stale") and events.t[i] > t_on]
    assert stale, texts
    return t_on, stale[0]


def _stale_seen(log, t_stale: float) -> float:  # noqa: ANN001
    """The loop's time at which it first took the newest goal, from the stale event at ``t_stale``."""
    events = log["/events"]
    text = next(s for i, s in enumerate(events["text"]) if events.t[i] == t_stale and "stale" in s)
    return float(text.split("since t=")[1].split(" s")[0])


def test_a_twist_goal_moves_the_robot_capped_like_the_hand(run):
    log = run["log"]
    cmd, st = log[TOPIC_COMMAND], log[TOPIC_ROBOT_STATE]
    texts = list(log["/events"]["text"])
    assert sum(s.startswith("assist: external goal on") for s in texts) == 3, texts   # twist, 2 pose targets
    assert sum(s.startswith("assist: goal stale") for s in texts) == 3, texts
    t_on, t_stale = _goal_events(log, "twist")
    on, stale = [t_on], [t_stale]
    v = np.linalg.norm(cmd["twist"][:, :3], axis=1)
    during = (cmd.t > on[0] + 0.15) & (cmd.t < stale[0] - GOAL_TIMEOUT_S - 0.01)
    print(f"goal: on for {stale[0] - on[0]:.3f} s of the loop's clock ({GOAL_S:g} s of goals sent on the wall clock)")
    # capped at safety.max_linear_speed_mps, along +x, with the speed cap's reason, as the hand's command
    assert np.allclose(v[during], CFG.safety.max_linear_speed_mps, rtol=1e-9, atol=1e-12)
    assert np.all(cmd["twist"][during, 0] > 0.99 * CFG.safety.max_linear_speed_mps)
    reasons = cmd["reasons"]
    assert all("speed_cap" in reasons[i] for i in np.flatnonzero(during))
    # the slew limit on the way up: no step above max_linear_accel_mps2 * period
    up = (cmd.t >= on[0] - PERIOD) & (cmd.t < on[0] + 0.15)
    assert np.max(np.diff(v[up])) <= CFG.safety.max_linear_accel_mps2 * PERIOD * (1 + 1e-9)
    # the robot moved along +x by what the command integrates to (the twin follows speedL)
    x = st["tcp_pose"][:, 0]
    x0 = x[np.argmin(np.abs(st.t - on[0]))]
    x1 = x[np.argmin(np.abs(st.t - (stale[0] + 0.3)))]
    expected = float(np.sum(cmd["twist"][(cmd.t >= on[0]) & (cmd.t < stale[0] + 0.3), 0]) * PERIOD)
    print(f"goal: robot moved {1e3 * (x1 - x0):.1f} mm along +x (the commands integrate to {1e3 * expected:.1f} mm)")
    assert x1 - x0 > 0.05
    assert x1 - x0 == pytest.approx(expected, rel=0.1)


def _assert_stale_leaves_within_3_cycles(run, t_stale: float, last_loop_ns: int, what: str) -> float:  # noqa: ANN001
    """The command falls off the speed cap within 3 cycles of the newest goal's first cycle + the time-out, then
    ramps down at the slew limit to rest. Returns the drop's lateness (s)."""
    cmd = run["log"][TOPIC_COMMAND]
    # the loop's time at which it first took the newest goal (in the event), no earlier than the newest cycle
    # this process had heard of just before it sent its last goal (a cycle heard of after the send may be later
    # than the one that took it)
    t_seen = _stale_seen(run["log"], t_stale)
    assert t_seen >= (last_loop_ns - run["offset_ns"]) / 1e9
    deadline = t_seen + GOAL_TIMEOUT_S
    v = np.linalg.norm(cmd["twist"][:, :3], axis=1)
    # the first cycle whose command falls off the cap: the assist is out
    after = np.flatnonzero((cmd.t > deadline - 0.05) & (v < CFG.safety.max_linear_speed_mps * (1 - 1e-9)))
    t_drop = cmd.t[after[0]]
    print(f"stale {what}: the command leaves the cap {1e3 * (t_drop - deadline):.2f} ms after the newest goal's "
          f"arrival + ros.goal_timeout_s ({GOAL_TIMEOUT_S:g} s); the stale event "
          f"{1e3 * (t_stale - deadline):.2f} ms")
    assert t_drop - deadline <= 3 * PERIOD + 1e-9
    # then down at the slew limit (the hands-off twin's own law adds a few mm/s while the tool decelerates)
    step = CFG.safety.max_linear_accel_mps2 * PERIOD
    k = int((CFG.safety.max_linear_speed_mps - 0.02) / step)
    assert np.allclose(np.diff(v[after[0] - 1:after[0] + k]), -step, rtol=1e-6)
    settled = (cmd.t > t_drop + 0.2) & (cmd.t < t_drop + 0.3)
    assert np.max(v[settled]) < 0.01
    return t_drop - deadline


def test_a_stale_goal_leaves_the_command_within_3_cycles(run):
    _on, t_stale = _goal_events(run["log"], "twist")
    _assert_stale_leaves_within_3_cycles(run, t_stale, run["goal_last_loop_ns"], "twist goal")


def test_a_pose_target_moves_the_tcp_there_capped_like_the_hand(run):
    log, L = run["log"], run["listener"]
    cmd, st = log[TOPIC_COMMAND], log[TOPIC_ROBOT_STATE]
    target, quat = np.array(run["pose_target"]), run["pose_quat"]
    t_on, t_stale = _goal_events(log, "pose target", 0)
    # the justification of POSE_TOL_M: the hands-off law's own speed in the listen window, before any goal
    w0, w1 = run["listen"]
    heard = [_t_log(run, m.header.stamp) for tr, m in L.got["command/twist"] if w0 <= tr <= w1]
    idle = (cmd.t >= heard[0]) & (cmd.t <= heard[-1])
    v = np.linalg.norm(cmd["twist"][:, :3], axis=1)
    print(f"pose target: the hands-off law's speed before any goal at most {1e3 * np.max(v[idle]):.3f} mm/s "
          f"(over the gain {1e3 * np.max(v[idle]) / POSE_GAIN:.4f} mm)")
    assert np.max(v[idle]) < HANDS_OFF_MAX_MPS
    # slewed up, capped at safety.max_linear_speed_mps with the speed cap's reason (the law asked for 0.4 m/s)
    cap, step = CFG.safety.max_linear_speed_mps, CFG.safety.max_linear_accel_mps2 * PERIOD
    a = np.flatnonzero((cmd.t >= t_on - PERIOD) & (cmd.t <= t_stale))
    assert np.max(np.diff(v[a])) <= step * (1 + 1e-9)
    assert np.max(v[a]) <= cap * (1 + 1e-12)
    at_cap = a[np.isclose(v[a], cap, rtol=1e-9)]
    assert len(at_cap) >= 5 and all("speed_cap" in cmd["reasons"][i] for i in at_cap)
    # the TCP at the target when the target went stale, and still there 0.2 s later; moving along the step only
    i_end = int(np.argmin(np.abs(st.t - t_stale)))
    i_later = int(np.argmin(np.abs(st.t - (t_stale + 0.2))))
    i0 = int(np.argmin(np.abs(st.t - t_on)))
    err = float(np.linalg.norm(st["tcp_pose"][i_end, :3] - target))
    err_later = float(np.linalg.norm(st["tcp_pose"][i_later, :3] - target))
    moved = st["tcp_pose"][i_end, :3] - st["tcp_pose"][i0, :3]
    print(f"pose target: moved {1e3 * moved[0]:.2f} mm along x (target {1e3 * POSE_STEP_M[0]:g} mm); "
          f"{1e3 * err:.3f} mm from the target at the stale event, {1e3 * err_later:.3f} mm 0.2 s later")
    assert err < POSE_TOL_M and err_later < POSE_TOL_M
    assert abs(moved[1]) < POSE_TOL_M and abs(moved[2]) < POSE_TOL_M
    xs = st["tcp_pose"][i0:i_end + 1, 0]
    assert np.min(xs) > target[0] - POSE_TOL_M       # no overshoot past the target
    # the orientation kept: the rotation from the target to the TCP's, under 1 mrad
    rv = st["tcp_pose"][i_end, 3:6]
    ang = float(np.linalg.norm(rv))
    qt = np.array([*(np.asarray(rv) / ang * math.sin(ang / 2)), math.cos(ang / 2)])
    assert 2 * math.acos(min(1.0, abs(float(np.dot(qt, quat))))) < 1e-3


def test_a_stale_pose_target_leaves_the_command_within_3_cycles(run):
    cmd = run["log"][TOPIC_COMMAND]
    t_on, t_stale = _goal_events(run["log"], "pose target", 1)
    v = np.linalg.norm(cmd["twist"][:, :3], axis=1)
    cap, step = CFG.safety.max_linear_speed_mps, CFG.safety.max_linear_accel_mps2 * PERIOD
    # the far target: at the cap (the speed cap's reason) from the end of the slew until it goes stale
    held = np.flatnonzero((cmd.t > t_on + cap / (step / PERIOD) + 0.02) & (cmd.t < t_stale - 0.01))
    assert len(held) > 50
    assert np.allclose(v[held], cap, rtol=1e-9) and all("speed_cap" in cmd["reasons"][i] for i in held)
    assert np.all(cmd["twist"][held, 1] > 0.99 * cap)    # along +y, toward the target
    _assert_stale_leaves_within_3_cycles(run, t_stale, run["far_last_loop_ns"], "pose target")


def test_the_services_act_within_50_ms(run):
    log, L = run["log"], run["listener"]
    events = log["/events"]
    texts = list(events["text"])
    # each call: its answer, and the loop's new state as the diagnostics tell a remote node (published at once on
    # a change of state), both within 50 ms of the call on the wall clock; and the loop's event in the log
    states = [(tr, {kv.key: kv.value for kv in s.values}) for tr, arr in L.got["/diagnostics"]
              for s in arr.status if s.name.endswith(": state")]
    for name, event, key, value in (("stop", "stop requested", "armed", "False"), ("arm", "re-armed", "armed", "True"),
                                    ("rebias", "rebias requested", "rebiasing", "True")):
        t_call, dt, resp = run[name]
        seen = [tr for tr, v in states if tr >= t_call and v[key] == value]
        assert seen, (name, states[-5:])
        print(f"service {name}: answered in {1e3 * dt:.1f} ms ({resp.message!r}); the new state heard "
              f"{1e3 * (seen[0] - t_call):.1f} ms after the call")
        assert resp.success, resp.message
        assert any(s.startswith(event) for s in texts), (name, texts)
        assert dt <= 0.050, f"{name}: answered in {1e3 * dt:.1f} ms"
        assert seen[0] - t_call <= 0.050, f"{name}: the new state heard {1e3 * (seen[0] - t_call):.1f} ms after"
    # after the stop, the loop's commands are zero and not armed until the re-arm
    cmd = log[TOPIC_COMMAND]
    t_stop = [events.t[i] for i, s in enumerate(texts) if s.startswith("stop requested")][0]
    t_arm = [events.t[i] for i, s in enumerate(texts) if s.startswith("re-armed") and events.t[i] > t_stop][0]
    sel = np.flatnonzero((cmd.t > t_stop + PERIOD / 2) & (cmd.t < t_arm))
    assert len(sel) > 10 and all("not_armed" in cmd["reasons"][i] for i in sel)
    assert np.all(cmd["twist"][sel] == 0.0)


# ---------------------------------------------------------------------------------------------- the breathing run
#: the breathing patient with the contact-force hold (issue 13): the hold's phase and gate on ROS 2. The hand lets
#: go ~6 s into the run's log; the gate's phase estimate needs two breaths (4 s each at 15/min), so 15 s of the
#: scenario see its first estimate (~10 s) and at least one open gate (~12 s)
BREATHING_S = 15.0
BREATHING_TOPICS = {  # topic -> (type, frame id (none: std_msgs has no header), nominal rate Hz)
    "command/twist": (TwistStamped, "base", CFG.ros.publish_rate_hz),
    "breathing/phase": (Float64, None, CFG.ros.publish_rate_hz),
    "breathing/gate": (Bool, None, CFG.ros.publish_rate_hz),
}


@pytest.fixture(scope="module")
def breathing(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ros_breathing")
    out = tmp / "sim"
    mp = pytest.MonkeyPatch()
    for k, v in _ros_env(tmp).items():
        mp.setenv(k, v)
    L = Listener(BREATHING_TOPICS)
    proc = subprocess.Popen(
        [sys.executable, "-m", "powersteer.cli", "sim", "--scenario", "breathing-hold", "--realtime", "--ros",
         "--ros-namespace", NS, "--seconds", f"{BREATHING_S:g}", "--set", "bias.samples=100",
         "--set", "fixture.hold.mode=force", "--out", str(out), "--no-plots", "--json"],
        env=_env(tmp), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        stdout, stderr = proc.communicate(timeout=120.0)
    finally:
        _end(proc, L, mp)
    assert proc.returncode == 0, stderr[-3000:]
    offsets = {v["clock_offset_ns"] for _t, v, _m in L.diag("loop")}
    assert len(offsets) == 1, offsets
    return {"listener": L, "log": read_log(out / "log.mcap"), "offset_ns": int(offsets.pop())}


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def test_the_breathing_phase_and_gate_arrive_and_equal_the_log(breathing):
    L, log = breathing["listener"], breathing["log"]
    hold = log["/control/hold"]
    every = int(round(CFG.control.rate_hz / CFG.ros.publish_rate_hz))
    # the log's hold at the published cycles (the log has one /control/hold row per cycle: the cycles' times step
    # by the period)
    assert np.allclose(np.diff(hold.t), PERIOD, rtol=1e-6, atol=1e-9)
    cmd = log[TOPIC_COMMAND]
    i0 = int(np.argmin(np.abs(cmd.t - hold.t[0])))
    assert abs(cmd.t[i0] - hold.t[0]) < 1e-9
    # type and rate: as many phase and gate messages as command twists (published with each one), none lost
    for topic, (typ, _frame, _rate) in BREATHING_TOPICS.items():
        got = L.got[topic]
        assert got and all(isinstance(m, typ) for _t, m in got), topic
    twists = [(_t_log(breathing, m.header.stamp), tr) for tr, m in L.got["command/twist"]]
    held = [(t, tr) for t, tr in twists if t >= hold.t[0] - 1e-9]
    phases = [m.data for _t, m in L.got["breathing/phase"]]
    gates = [m.data for _t, m in L.got["breathing/gate"]]
    print(f"{len(held)} command twists from the hold's first cycle, {len(phases)} phases, {len(gates)} gates")
    assert len(phases) == len(gates)
    assert abs(len(phases) - len(held)) <= 2, (len(phases), len(held))
    # the rate on the wall clock, against the command twist's (the twin's pace)
    for topic in ("breathing/phase", "breathing/gate"):
        tr = np.array([t for t, _m in L.got[topic]])
        tw = np.array([t for _s, t in held])
        r, r_ref = (len(tr) - 1) / (tr[-1] - tr[0]), (len(tw) - 1) / (tw[-1] - tw[0])
        print(f"{topic}: {r:.2f} Hz received, command/twist {r_ref:.2f} Hz (nominal {CFG.ros.publish_rate_hz:g})")
        assert abs(r / r_ref - 1.0) <= 0.05
    # the values: the received sequence is the log's, at every n-th cycle from the first received one
    ph_log = np.asarray(hold["phase"], float)
    gate_log = np.asarray(hold["gate"], bool)
    first = next(k for k, p in enumerate(phases) if math.isfinite(p))
    n = len(phases) - first

    def matches(j: int) -> bool:
        idx = j + every * np.arange(n)
        idx = idx[idx < len(ph_log)]
        return len(idx) > n - 3 and all(_same(phases[first + k], float(ph_log[jj])) and
                                        gates[first + k] == bool(gate_log[jj]) for k, jj in enumerate(idx))

    # the first finite phase received is in the log; from there on, every received value is the log's every n-th
    # cycle. The gate updates its phase every few cycles, so the alignment is known to within those cycles: the
    # offsets that fit are neighbours
    found = [int(j) for j in np.flatnonzero(ph_log == phases[first]) if matches(int(j))]
    assert found and found[-1] - found[0] < every, found
    assert all(math.isnan(p) for p in phases[:first])
    # the breathing was estimated and the gate opened and closed again in the run
    assert np.isfinite(ph_log).any() and any(gates) and not all(gates[first:])
    # the diagnostics' hold status, stamped, with the phase and gate
    hs = L.diag("hold")
    assert hs and {"target_n", "force_n", "phase", "gate", "holding"} <= set(hs[-1][1])
    assert any(v["gate"] == "True" for _t, v, _m in hs)
