"""URRobot.robot_state reads one RTDE packet's fields together: ur_rtde's receive getters each lock the received
state for one field, so a packet can land between two of them (a pose of one packet beside the joint speeds of the
next). The timestamp read before and after the fields tells; the state is read again while it changed, at most
``devices.ur_state_read_attempts`` times. A receive interface written from that behaviour stands in for ur_rtde."""

from __future__ import annotations

import threading

import numpy as np

from powersteer.config import Config
from powersteer.devices.ur import ROBOT_MODE_RUNNING, SAFETY_MODE_NORMAL, URRobot


class _Receive:
    """Packets k = 0, 1, 2, ...: timestamp 0.002 k, every field 10 k + its index; a new packet lands after the
    ``land_after``-th call of getActualQ (each, for ``every_read``)."""

    def __init__(self, land_after: int = 1, every_read: bool = False) -> None:
        self.k, self.q_calls, self.land_after, self.every_read = 0, 0, land_after, every_read

    def getTimestamp(self) -> float:  # noqa: N802 - ur_rtde's names
        return 0.002 * self.k

    def getActualTCPPose(self) -> list[float]:  # noqa: N802
        return [10.0 * self.k + i for i in range(6)]

    def getActualTCPSpeed(self) -> list[float]:  # noqa: N802
        return [10.0 * self.k + i + 0.5 for i in range(6)]

    def getActualQ(self) -> list[float]:  # noqa: N802
        q = [10.0 * self.k + i + 0.25 for i in range(6)]
        self.q_calls += 1
        if self.every_read or self.q_calls == self.land_after:
            self.k += 1           # the next packet lands between getActualQ and getActualQd
        return q

    def getActualQd(self) -> list[float]:  # noqa: N802
        return [10.0 * self.k + i + 0.75 for i in range(6)]

    def getRobotMode(self) -> int:  # noqa: N802
        return ROBOT_MODE_RUNNING

    def getSafetyMode(self) -> int:  # noqa: N802
        return SAFETY_MODE_NORMAL


def _robot(rcv: _Receive) -> URRobot:
    """A URRobot on ``rcv`` without a connection (robot_state's own state only; a command was sent this cycle, so
    no watchdog kick)."""
    r = URRobot.__new__(URRobot)
    r.host, r.cfg, r.lost = "127.0.0.1", Config(), None
    r._lock = threading.RLock()
    r._last_ts, r._last_arrival, r._commanded = None, 0.0, True
    r.torn_reads, r._state_attempts = 0, Config().devices.ur_state_read_attempts
    r._need = lambda which: rcv   # type: ignore[method-assign]
    return r


def _packet(st) -> set[int]:  # noqa: ANN001
    """The packets the state's fields came from."""
    vals = [*st.tcp_pose, *st.tcp_twist, *st.joint_positions, *st.joint_velocities]
    return {int(v // 10) for v in vals}


def test_a_read_that_straddles_a_packet_is_read_again_from_one_packet():
    rcv = _Receive(land_after=1)
    robot = _robot(rcv)
    st = robot.robot_state()
    assert _packet(st) == {1} and robot.torn_reads == 1
    assert np.allclose(st.joint_velocities, [10.75 + i for i in range(6)])
    # a read with no packet landing: one pass, nothing torn
    robot._commanded = True
    st2 = robot.robot_state()
    assert _packet(st2) == {1} and robot.torn_reads == 1 and rcv.q_calls == 3


def test_without_the_timestamp_check_the_same_read_would_mix_two_packets():
    # the reference: the getters alone, in robot_state's order, give a pose of packet 0 and joint speeds of packet 1
    rcv = _Receive(land_after=1)
    pose, q, qd = rcv.getActualTCPPose(), rcv.getActualQ(), rcv.getActualQd()
    assert int(pose[0] // 10) == 0 and int(q[0] // 10) == 0 and int(qd[0] // 10) == 1


def test_packets_landing_at_every_read_end_after_the_configured_attempts():
    rcv = _Receive(every_read=True)
    robot = _robot(rcv)
    n = Config().devices.ur_state_read_attempts
    st = robot.robot_state()
    assert robot.torn_reads == n and rcv.q_calls == n
    assert len(st.joint_positions) == 6 and st.running
