"""Real-time scheduling of the loop's thread (powersteer.session.realtime, run.realtime_priority; issue 19).

Each scheduling change runs in a thread of its own (Linux: ``sched_setscheduler(0, ...)`` acts on the calling
thread), so pytest's thread keeps its policy.
"""

from __future__ import annotations

import os
import threading
from types import SimpleNamespace

import pytest

from powersteer.config import ConfigError, load_config
from powersteer.devices.ur import URRobot
from powersteer.session import realtime as rt

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux scheduling calls")


def _in_thread(fn):  # noqa: ANN001, ANN202
    out: list = []
    th = threading.Thread(target=lambda: out.append(fn()))
    th.start()
    th.join(10.0)
    return out[0]


def _fifo_permitted() -> bool:
    def probe() -> bool:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        except PermissionError:
            return False
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        return True
    return _in_thread(probe)


def test_defaults_and_bounds():
    cfg = load_config()
    assert cfg.run.realtime_priority == 80 and cfg.run.cpu_affinity == () and cfg.run.lock_memory is False
    assert cfg.run.rtde_receive_priority == 90 and cfg.run.rtde_control_priority == 85
    for bad in ("run.realtime_priority=100", "run.realtime_priority=-1", "run.cpu_affinity=[-1]"):
        with pytest.raises(ConfigError, match=bad.split("=")[0].split(".")[1]):
            load_config(None, [bad])


def test_priority_zero_changes_nothing():
    def go():
        before = os.sched_getscheduler(0)
        st = rt.apply_realtime(0)
        return before, os.sched_getscheduler(0), st
    before, after, st = _in_thread(go)
    assert before == after
    assert st.message is None and st.summary()["requested_priority"] == 0
    assert st.summary()["affinity"] == sorted(os.sched_getaffinity(0))


def test_refused_priority_says_the_fix_and_goes_on(monkeypatch):
    def refuse(*a):  # noqa: ANN002
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(rt.os, "sched_setscheduler", refuse)
    st = _in_thread(lambda: rt.apply_realtime(80))
    assert not st.fifo and st.policy == "SCHED_OTHER" and st.priority == 0
    msg = st.message
    assert "not permitted" in msg and "run.realtime_priority" in msg
    assert "rtprio" in msg and "realtime" in msg and "limits.d" in msg   # the fix: an rtprio limit, a realtime group
    assert st.summary()["message"] == msg


def test_bad_affinity_names_the_key():
    n = os.cpu_count() or 1
    st = _in_thread(lambda: rt.apply_realtime(0, (n + 4096,)))
    assert "run.cpu_affinity" in st.message
    assert st.affinity == sorted(os.sched_getaffinity(0))   # unchanged


@pytest.mark.skipif(not _fifo_permitted(), reason="SCHED_FIFO not permitted on this machine")
def test_fifo_in_force_then_restored_and_ur_rtde_priorities():
    cfg = load_config(None, ["run.rtde_receive_priority=61", "run.rtde_control_priority=62"])
    fake = SimpleNamespace(cfg=cfg)
    cpu = sorted(os.sched_getaffinity(0))[-1]

    def go():
        outside = URRobot._rt_priority(fake, "receive")
        st = rt.apply_realtime(7, (cpu,))
        during = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, sorted(os.sched_getaffinity(0)),
                  URRobot._rt_priority(fake, "receive"), URRobot._rt_priority(fake, "control"))
        child: list = []
        th = threading.Thread(target=lambda: child.append((os.sched_getscheduler(0),
                                                           os.sched_getparam(0).sched_priority)))
        th.start()
        th.join()
        st.restore()
        after = (os.sched_getscheduler(0), sorted(os.sched_getaffinity(0)))
        return outside, st, during, child[0], after
    outside, st, during, child, after = _in_thread(go)
    assert outside == -1   # not real-time: ur_rtde is told to leave its threads alone
    assert st.fifo and st.priority == 7 and st.message is None and st.affinity == [cpu]
    assert during == (os.SCHED_FIFO, 7, [cpu], 61, 62)
    assert child == (os.SCHED_FIFO, 7)   # a thread started by the loop's thread inherits its policy
    assert after == (os.SCHED_OTHER, sorted(os.sched_getaffinity(0)))


def _policy() -> tuple[int, int]:
    return os.sched_getscheduler(0), os.sched_getparam(0).sched_priority


def test_a_thread_priority_block_for_the_threads_started_there_then_the_callers_again():
    if not _fifo_permitted():
        pytest.skip("SCHED_FIFO not permitted here")

    def go():
        st = rt.apply_realtime(9)
        before = _policy()
        seen = {}
        for name, prio in (("normal", 0), ("below", 5)):
            child: list = []
            with rt.thread_priority(prio) as got:
                inside = _policy()
                th = threading.Thread(target=lambda c=child: c.append(_policy()))   # a middleware's own thread
                th.start()
                th.join()
            seen[name] = (got, inside, child[0], _policy())
        with rt.normal_priority():
            with rt.normal_priority() as nested:   # already normal: nothing to change, nothing to restore
                pass
            still = _policy()
        st.restore()
        return before, seen, nested, still
    before, seen, nested, still = _in_thread(go)
    assert before == (os.SCHED_FIFO, 9)
    normal = (os.SCHED_OTHER, 0)
    assert seen["normal"] == (normal, normal, normal, before)
    assert seen["below"] == ((os.SCHED_FIFO, 5), (os.SCHED_FIFO, 5), (os.SCHED_FIFO, 5), before)
    assert nested == normal and still == normal


def _thread_policies() -> dict[int, tuple[int, int]]:
    """Every thread of this process: its scheduling policy and real-time priority (``/proc/self/task/<tid>/stat``,
    fields 41 and 40)."""
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[int(tid)] = (int(fields[38]), int(fields[37]))   # after the command name, field N is at N - 3
    return out


def test_a_middleware_runs_below_the_loop():
    assert rt.middleware_priority(80, 10) == 10
    assert rt.middleware_priority(5, 10) == 4        # capped below the loop
    assert rt.middleware_priority(1, 10) == 0        # no room below: normal scheduling
    assert rt.middleware_priority(0, 10) == 0 and rt.middleware_priority(80, 0) == 0


@pytest.mark.parametrize("dds, want", [(10, (os.SCHED_FIFO, 10)), (0, (os.SCHED_OTHER, 0))])
def test_the_ros_bridges_dds_threads_run_below_the_loop_under_a_real_time_caller(dds, want):
    pytest.importorskip("rclpy", reason="the ROS 2 extra (make ros) is not installed")
    if not _fifo_permitted() or not os.path.isdir("/proc/self/task"):
        pytest.skip("SCHED_FIFO or /proc not available here")
    from powersteer.ros.bridge import RosBridge

    cfg = load_config(None, [f"ros.dds_priority={dds}"])   # run.realtime_priority 80: the loop's

    def go():
        st = rt.apply_realtime(cfg.run.realtime_priority)
        old = set(_thread_policies())
        bridge = RosBridge(cfg, namespace="/ps_prio_test")
        try:
            bridge.prepare()
            new = {tid: pol for tid, pol in _thread_policies().items() if tid not in old}
            mine = _policy()
        finally:
            bridge.close()
            st.restore()
        return new, mine
    new, mine = _in_thread(go)
    assert mine == (os.SCHED_FIFO, cfg.run.realtime_priority)   # the caller's own policy is back
    assert new, "creating a ROS 2 node started no thread"
    # every thread the node started: at ros.dds_priority (below the loop's 80), or normal scheduling with 0;
    # without thread_priority they all ran at the caller's SCHED_FIFO 80
    assert set(new.values()) == {want}, new
