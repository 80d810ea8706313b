"""Side channels of the run session: every cycle reaches a tap once, as the log recorded it; a full tap drops its
oldest and never changes the run; a stop request (a view's button, a service, ``s`` + Enter) makes the next command
zero and a re-arm undoes it; the operator's messages reach the tap's feed.

Deterministic on the twin (simulation time, no sleeps), through the same :class:`~powersteer.session.Session` as
``powersteer run``.
"""

from __future__ import annotations

import numpy as np
import pytest

from powersteer.config import load_config
from powersteer.record import TOPIC_COMMAND, Recorder, read_log
from powersteer.session import build_controller
from powersteer.session.channels import Snapshot, Tap
from powersteer.session.twin import twin_session
from powersteer.session.wallclock import parse_operator_line

N_SAMPLES = 100   # bias.samples: 1 s of wrist samples at 100 Hz, a short start-up


def _start(tmp_path, taps=(), scenario: str = "circles", record: bool = True):
    from powersteer.twin import Twin

    cfg, ctl = build_controller(load_config(None, [f"bias.samples={N_SAMPLES}"]))
    twin = Twin(cfg, scenario=scenario, seed=0)
    twin.hold_scenario()
    rec = Recorder(tmp_path / "log.mcap", config=cfg.record) if record else None
    s, tick = twin_session(cfg, ctl, twin, rec, record_truth=False)
    for tap in taps:
        s.attach(tap)
    rb = s.rebias_at_start(tick)
    assert rb is not None and rb.applied, rb
    assert s.arm_when_hands_off(tick)
    twin.start_scenario()
    return ctl, twin, s, tick, rec


@pytest.fixture(scope="module")
def tapped_run(tmp_path_factory):
    """1 s of the circles scenario with a roomy tap and a one-slot tap attached, recorded."""
    tmp = tmp_path_factory.mktemp("tapped")
    big, small = Tap(maxlen=5000), Tap(maxlen=1)
    ctl, twin, s, tick, rec = _start(tmp, (big, small))
    cmds = [tick() for _ in range(500)]
    rec.close()
    return big, small, s, cmds, read_log(tmp / "log.mcap")


def test_every_cycle_reaches_the_tap_once_with_the_logged_command(tapped_run):
    big, small, s, cmds, log = tapped_run
    snaps = big.drain()
    assert big.dropped == 0 and big.pushed == len(snaps) == s.loop.stats.cycles
    # the start-up's cycles and the scenario's: one snapshot each, times strictly increasing
    t = np.array([x.t for x in snaps])
    assert np.all(np.diff(t) > 0)
    assert all(isinstance(x, Snapshot) for x in snaps)
    # the last 500 are the scenario's commands, the same objects the loop returned
    assert [x.command for x in snaps[-500:]] == cmds
    assert all(x.armed for x in snaps[-500:]) and not any(x.latched for x in snaps[-500:])
    assert any(x.rebiasing for x in snaps[:50])   # the start-up average
    # the log's /control/command is the tap's, cycle for cycle
    logged = log[TOPIC_COMMAND]
    np.testing.assert_array_equal(logged.t[-500:], t[-500:])
    np.testing.assert_array_equal(logged["twist"][-500:], np.array([x.command.twist_list() for x in snaps[-500:]]))
    # the hand moved the probe: the tap carries real motion, not zeros
    assert max(float(np.linalg.norm(x.command.twist_list()[:3])) for x in snaps[-500:]) > 0.01


def test_a_full_tap_keeps_the_newest_and_counts_what_it_dropped(tapped_run):
    big, small, s, cmds, _ = tapped_run
    held = small.drain()
    assert len(held) == 1 and held[0].command is cmds[-1]
    assert small.dropped == small.pushed - 1 == s.loop.stats.cycles - 1


def test_a_tap_does_not_change_the_run(tmp_path):
    a = _start(tmp_path / "a", record=False)
    b = _start(tmp_path / "b", (Tap(maxlen=3),), record=False)
    ta = [a[3]().twist_list() for _ in range(300)]
    tb = [b[3]().twist_list() for _ in range(300)]
    assert ta == tb


def test_a_stop_request_zeroes_the_next_command_and_a_rearm_restores_motion(tmp_path):
    tap = Tap()
    ctl, twin, s, tick, _ = _start(tmp_path, (tap,), record=False)
    for _ in range(400):
        cmd = tick()
    assert ctl.armed and any(cmd.twist_list())
    cfg = s.cfg
    v0 = float(np.linalg.norm(cmd.twist_list()[:3]))
    s.requests.stop_now()           # from any thread; the loop takes it after its next step
    tick()
    assert not ctl.armed
    # disarmed: the command slews to zero at the linear slew limit and stays there
    n_zero = int(np.ceil(v0 / cfg.safety.max_linear_accel_mps2 / cfg.control.period_s)) + 1
    after = [tick() for _ in range(n_zero + 50)]
    speeds = [float(np.linalg.norm(c.twist_list()[:3])) for c in after]
    assert all(b <= a + 1e-12 for a, b in zip(speeds, speeds[1:], strict=False))
    assert all(not any(c.twist_list()) for c in after[n_zero:])
    notes = [text for _, text in tap.drain_notes()]
    assert any(n.startswith("stopped on request") for n in notes), notes
    assert s.requests.result["stop"] is True
    # the hand still holds the tool: the safe arm refuses the re-arm; once it lets go, the re-arm goes through
    s.requests.rearm.set()
    tick()
    assert not ctl.armed
    from powersteer.twin.operator import HandIntent

    twin.set_hand_intent(HandIntent(grip=False))
    for _ in range(int(round((cfg.safety.arm_hands_off_s + 0.3) / cfg.control.period_s))):
        tick()
    s.requests.rearm.set()
    tick()
    assert ctl.armed
    twin.set_hand_intent(None)      # the scenario's hand takes hold again
    moving = [tick() for _ in range(300)]
    assert any(any(c.twist_list()) for c in moving)
    assert any(n.startswith("re-armed") for _, n in tap.drain_notes())


def test_a_stop_key_is_a_stop_request():
    for line in ("s\n", " S ", "stop", "STOP\r\n"):
        assert parse_operator_line(line) == "stop"
    assert parse_operator_line("st") == "help"


def test_a_tap_refuses_a_size_below_one():
    with pytest.raises(ValueError, match="at least one"):
        Tap(maxlen=0)


class _Channel:
    """A side channel that keeps every snapshot it is handed, from its own thread, and can refuse to start."""

    def __init__(self, refuse: str | None = None) -> None:
        import threading

        self.refuse, self.tap, self.session, self.closed = refuse, Tap(maxlen=100_000), None, 0
        self.got: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    def start(self, session) -> None:  # noqa: ANN001
        from powersteer.session.channels import SideChannelError

        if self.refuse:
            raise SideChannelError(self.refuse)
        self.session = session
        session.attach(self.tap)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.wait(0.01):
            self.got.extend(self.tap.drain())

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        self.got.extend(self.tap.drain())
        self.closed += 1


def test_the_twin_driver_starts_a_side_channel_with_the_session_and_closes_it_once(tmp_path):
    from powersteer.session.twin import run_twin

    ch = _Channel()
    cfg = load_config(None, [f"bias.samples={N_SAMPLES}"])
    summary = run_twin(cfg, "circles", seconds=0.5, out_dir=tmp_path, plots=False, snapshot=False,
                       side_channels=[ch])
    assert ch.closed == 1 and ch.session is not None
    assert len(ch.got) == ch.session.loop.stats.cycles == ch.tap.pushed
    assert summary["scenario"] == "circles"


def test_a_side_channel_that_cannot_start_stops_the_twin_run_with_its_message(tmp_path):
    from powersteer.session.twin import TwinRunError, run_twin

    ok, bad = _Channel(), _Channel(refuse="view: port 8080 on 127.0.0.1 is in use; pass --view PORT")
    cfg = load_config(None, [f"bias.samples={N_SAMPLES}"])
    with pytest.raises(TwinRunError, match="port 8080 on 127.0.0.1 is in use"):
        run_twin(cfg, "circles", seconds=0.5, out_dir=tmp_path, plots=False, snapshot=False,
                 side_channels=[ok, bad])
    assert ok.closed == 1 and bad.closed == 0


class _PreparedChannel(_Channel):
    """A channel with a session-free ``prepare()``: it records when it ran, at which scheduling policy, and can
    refuse."""

    def __init__(self, refuse_prepare: str | None = None) -> None:
        super().__init__()
        self.refuse_prepare, self.prepared, self.started = refuse_prepare, 0, 0
        self.policy: int | None = None

    def prepare(self) -> None:
        import os

        from powersteer.session.channels import SideChannelError

        self.policy = os.sched_getscheduler(0) if hasattr(os, "sched_getscheduler") else None
        if self.refuse_prepare:
            raise SideChannelError(self.refuse_prepare)
        self.prepared += 1

    def start(self, session) -> None:  # noqa: ANN001
        self.started += 1
        super().start(session)


def _wallclock_run(tmp_path, channels):  # noqa: ANN001
    """``powersteer run`` against nothing: the first sensor check (the wrist stream through the robot's address,
    a free loopback address) refuses the start-up."""
    import io

    from powersteer.emulators.system_process import system_ports
    from powersteer.emulators.ur import free_loopback_host
    from powersteer.hardware import RunSession

    cfg = load_config(None, ["run.first_sample_timeout_s=0.3", "run.realtime_priority=80"])
    host = free_loopback_host(system_ports(cfg))
    return RunSession(cfg, host, probe="none", out_dir=tmp_path, yes=True, plots=False, stream=io.StringIO(),
                      side_channels=channels)


def test_a_wall_clock_run_prepares_its_channels_before_any_device_at_normal_priority(tmp_path):
    import os

    from powersteer.hardware import EXIT_STARTUP

    ch = _PreparedChannel()
    s = _wallclock_run(tmp_path, [ch])
    assert s.run() == EXIT_STARTUP
    # prepared, never started (the start-up stopped at the first device), closed once
    assert (ch.prepared, ch.started, ch.closed) == (1, 0, 1)
    assert "wrist" in s.exit_reason
    # at the scheduling the process had, not the loop's SCHED_FIFO (run.realtime_priority = 80): the threads a
    # middleware starts in prepare() inherit it
    if hasattr(os, "sched_getscheduler"):
        assert ch.policy == os.sched_getscheduler(0) == os.SCHED_OTHER


def test_a_channel_that_cannot_prepare_stops_the_run_before_any_device(tmp_path):
    from powersteer.hardware import EXIT_STARTUP

    ok, bad = _PreparedChannel(), _PreparedChannel(refuse_prepare="--ros: the ROS 2 node could not start: test")
    s = _wallclock_run(tmp_path, [ok, bad])
    assert s.run() == EXIT_STARTUP
    assert s.exit_reason == "--ros: the ROS 2 node could not start: test"
    assert (ok.prepared, ok.started, ok.closed) == (1, 0, 1) and (bad.prepared, bad.closed) == (0, 0)
    assert not (tmp_path / "log.mcap").exists()
