"""``--ros`` on the two wall-clock entry points, with the real rclpy between separate processes on loopback:
``powersteer emulate --ros`` (the emulated bench's robot as a UR driver shows it) and ``powersteer run --ros``
against that bench (the run's loop, as on a robot). This process listens to both namespaces.

Checks: each topic's type, frame id and rate (within 5 %); the run's published command and joint states equal its
MCAP log; the bench's joint states step by the publish period of the twin's clock, named as ur_description does.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy", reason="the ROS 2 extra (make ros) is not installed")
pytest.importorskip("rtde_control")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from powersteer.config import Config  # noqa: E402
from powersteer.emulators.system_process import system_ports  # noqa: E402
from powersteer.emulators.ur import free_loopback_host  # noqa: E402
from powersteer.record import TOPIC_COMMAND, TOPIC_ROBOT_STATE, read_log  # noqa: E402
from powersteer.session.realtime import normal_priority  # noqa: E402
from test_run_helpers import TEST_OVERRIDES, make_config  # noqa: E402

pytestmark = pytest.mark.realtime

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "powersteer.cli"]
EMU, RUN = "/ps_bench_emu", "/ps_bench_run"
CFG = Config()
RATE = CFG.ros.publish_rate_hz
RUN_S = 7.0   # armed; the hand starts 6 s after the control script (the home move, the rebias and the arming first)
UR_JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
             "wrist_3_joint"]
TOPICS = {  # topic -> (type, frame id)
    f"{EMU}/joint_states": (JointState, ""),
    f"{EMU}/tcp/pose": (PoseStamped, "base"),
    f"{RUN}/command/twist": (TwistStamped, "base"),
    f"{RUN}/joint_states": (JointState, ""),
    f"{RUN}/tcp/pose": (PoseStamped, "base"),
    f"{RUN}/hand/wrench": (WrenchStamped, "grip"),
    "/diagnostics": (DiagnosticArray, None),
}


def _ros_env(tmp: Path) -> dict[str, str]:
    return {"ROS_DOMAIN_ID": str(10 + (os.getpid() + 45) % 90), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "ROS_LOG_DIR": str(tmp / "roslog")}


def _stamp_s(m) -> float:  # noqa: ANN001
    return m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec


@pytest.fixture(scope="module")
def bench_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ros_bench")
    env_ros = _ros_env(tmp)
    mp = pytest.MonkeyPatch()
    for k, v in env_ros.items():
        mp.setenv(k, v)
    env = dict(os.environ, **env_ros, PYTHONPATH=str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    got: dict[str, list] = {t: [] for t in TOPICS}
    spinning = [True]
    # this process's node stands in for a lab's node on another machine: at normal priority (its DDS threads and
    # its spin thread), not at the real-time priority pytest runs these tests at (tests/conftest.py), where its
    # thousand callbacks a second would take the cores from the bench's and the run's real-time threads
    with normal_priority():
        ctx = rclpy.Context()
        rclpy.init(context=ctx)
        node = rclpy.create_node("ps_bench_listener", context=ctx)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        for topic, (typ, _f) in TOPICS.items():
            node.create_subscription(typ, topic, lambda m, lst=got[topic]: lst.append((time.time(), m)), qos)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)

        def spin() -> None:
            while spinning[0] and ctx.ok():
                ex.spin_once(timeout_sec=0.05)

        th = threading.Thread(target=spin, daemon=True)
        th.start()
    cfg = make_config()
    over = [a for o in (*TEST_OVERRIDES, "twin.scenario.circles_turns=40") for a in ("--set", o)]
    host = free_loopback_host(system_ports(cfg))
    emu = subprocess.Popen([*CLI, "emulate", "--scenario", "circles", "--host", host, "--start-after", "6.0",
                            "--json", "--ros", "--ros-namespace", EMU, *over], env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    out = tmp / "run"
    res: dict = {}
    try:
        ep = json.loads(emu.stdout.readline())
        r = subprocess.run([*CLI, "run", "--robot", host, "--wrist", ep["wrist"], "--probe", ep["probe"], "--yes",
                            "--no-plots", "--out", str(out), "--seconds", f"{RUN_S:g}", "--ros", "--ros-namespace",
                            RUN, *over], env=env, capture_output=True, text=True, stdin=subprocess.DEVNULL,
                           timeout=120.0)
        res["rc"], res["stderr"] = r.returncode, r.stderr
        time.sleep(0.3)
    finally:
        if emu.poll() is None:
            emu.send_signal(signal.SIGINT)
        try:
            emu.wait(timeout=20.0)
        except subprocess.TimeoutExpired:
            emu.kill()
            emu.wait()
        spinning[0] = False
        th.join(timeout=2.0)
        ex.shutdown()
        node.destroy_node()
        ctx.shutdown()
        mp.undo()
    assert res["rc"] == 0, res["stderr"][-3000:]
    res["got"], res["log"] = got, read_log(out / "log.mcap")
    offsets = {kv.value for _t, arr in got["/diagnostics"] for s in arr.status
               if s.name == f"{RUN.strip('/')}: loop" for kv in s.values if kv.key == "clock_offset_ns"}
    assert len(offsets) == 1, offsets
    res["offset_s"] = int(offsets.pop()) * 1e-9
    return res


def test_both_entry_points_publish_with_their_types_frames_and_rates(bench_run):
    got = bench_run["got"]
    for topic, (typ, frame) in TOPICS.items():
        msgs = got[topic]
        assert msgs, f"{topic}: nothing received"
        assert all(isinstance(m, typ) for _t, m in msgs), topic
        if frame is not None:
            assert {m.header.frame_id for _t, m in msgs} == {frame}, topic
    for topic in (f"{EMU}/joint_states", f"{RUN}/joint_states"):
        assert all(list(m.name) == UR_JOINTS and len(m.position) == 6 and len(m.velocity) == 6
                   for _t, m in got[topic]), topic
    # the run's loop is on the wall clock: its topics at the publish rate, every n-th cycle (the median stamp step
    # one publish period), and received at the rate they were published (none lost, no backlog)
    for topic in (f"{RUN}/command/twist", f"{RUN}/tcp/pose", f"{RUN}/hand/wrench"):
        st = np.array([_stamp_s(m) for _t, m in got[topic]])
        tr = np.array([t for t, _m in got[topic]])
        sel = st >= st[-1] - (RUN_S - 0.5)   # the last seconds of the run (armed, streaming)
        rate = (sel.sum() - 1) / (tr[sel][-1] - tr[sel][0])
        published = (sel.sum() - 1) / (st[sel][-1] - st[sel][0])
        print(f"{topic}: {rate:.2f} Hz received, {published:.2f} Hz published (nominal {RATE:g})")
        assert np.median(np.diff(st[sel])) == pytest.approx(1.0 / RATE, rel=0.02), topic
        assert abs(rate / published - 1.0) <= 0.05, f"{topic}: {rate:.2f} Hz received, {published:.2f} published"
        assert abs(published / RATE - 1.0) <= 0.05, f"{topic}: {published:.2f} Hz published, nominal {RATE:g}"
    # the bench publishes on the twin's clock: its stamps step by the publish period, none lost; on the wall clock
    # at the twin's pace
    for topic in (f"{EMU}/joint_states", f"{EMU}/tcp/pose"):
        st = np.array([_stamp_s(m) for _t, m in got[topic]])
        tr = np.array([t for t, _m in got[topic]])
        d = np.diff(st)
        assert np.median(d) == pytest.approx(1.0 / RATE, rel=1e-3), topic
        assert np.max(d) < 1.5 / RATE, f"{topic}: a message lost"
        pace = (st[-1] - st[0]) / (tr[-1] - tr[0])
        rate = (len(tr) - 1) / (tr[-1] - tr[0])
        print(f"{topic}: {rate:.2f} Hz received, the twin's pace {pace:.3f}")
        assert abs(rate / (RATE * pace) - 1.0) <= 0.05, topic
    # the run armed and said so on the diagnostics
    states = [{kv.key: kv.value for kv in s.values} for _t, arr in got["/diagnostics"] for s in arr.status
              if s.name == f"{RUN.strip('/')}: state"]
    assert any(v["armed"] == "True" for v in states)


def test_the_runs_topics_equal_its_log(bench_run):
    got, log, off = bench_run["got"], bench_run["log"], bench_run["offset_s"]
    cmd, st = log[TOPIC_COMMAND], log[TOPIC_ROBOT_STATE]

    def row(table, t: float) -> int:  # noqa: ANN001
        i = int(np.argmin(np.abs(table.t - t)))
        assert abs(table.t[i] - t) < 2e-6, f"no log row at t={t}"
        return i

    n = 0
    for _tr, m in got[f"{RUN}/command/twist"]:
        i = row(cmd, _stamp_s(m) - off)
        a, b = m.twist.linear, m.twist.angular
        assert np.allclose([a.x, a.y, a.z, b.x, b.y, b.z], cmd["twist"][i], rtol=0, atol=1e-12)
        n += 1
    moving = 0
    for _tr, m in got[f"{RUN}/joint_states"]:
        i = row(st, _stamp_s(m) - off)
        assert list(m.position) == st["joint_positions"][i].tolist()
        assert list(m.velocity) == st["joint_velocities"][i].tolist()
        moving += float(np.max(np.abs(m.velocity))) > 1e-3
    print(f"{n} command twists and {len(got[f'{RUN}/joint_states'])} joint states equal the log; "
          f"{moving} with a joint moving")
    assert n > RATE * (RUN_S - 1.0) and moving > 0

