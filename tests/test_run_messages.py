"""What ``powersteer run`` tells the operator and records, without a robot or sensors (no real time).

* a probe lost while it touched the patient: one FAULT message saying what happened and what to do;
* the loop's fault counter starts with each sensor's first sample (the start-up cycles before it are no fault);
* the summary's sensor rates: the armed window's samples over its duration (the readers' own rate is 0 once
  they are stopped, when the summary is written);
* the calibration and probe-correction files are checked before any device is opened (usage error, exit 2);
* the reader's messages: a denied serial open names the dialout group and udev, a repeated problem is logged
  once per episode, the "no sample" start-up message has one full stop.
"""

from __future__ import annotations

import errno
import io
import logging
import time
from types import SimpleNamespace

import numpy as np
import pytest

from powersteer.config import Config, load_config
from powersteer.core.controller import Controller
from powersteer.core.types import ProbeSample, Reason, RobotState, WrenchSample
from powersteer.devices.reader import SerialReader
from powersteer.hardware import EXIT_STARTUP, EXIT_USAGE, RunSession
from powersteer.loop import ControlLoop
from powersteer.session.messages import FaultAnnouncer, Names
from powersteer.session.messages import sentence as _sentence
from powersteer.session.summary import reader_stats as _reader_stats


def _session(cfg: Config | None = None, **kw) -> RunSession:
    kw.setdefault("probe", "variense:/dev/powersteer-test-probe")
    kw.setdefault("stream", io.StringIO())
    kw.setdefault("status_tty", False)
    kw.setdefault("plots", False)
    return RunSession(cfg or Config(), "127.0.0.1", **kw)


def _announcer(cfg: Config, probe_error: str | None, **kw) -> FaultAnnouncer:
    """The session's fault messages, as ``powersteer run`` names its devices; :attr:`messages` collects them."""
    messages: list[str] = []
    a = FaultAnnouncer(cfg, Names("127.0.0.1", "robotiq-tcp:127.0.0.1:63351", "variense:/dev/powersteer-test-probe"),
                       messages.append, errors=lambda: (None, probe_error), **kw)
    a.messages = messages
    return a


# ---------------------------------------------------------------------------------------- probe lost in contact
def test_probe_lost_in_contact_is_one_fault_message_with_what_happened_and_what_to_do():
    cfg = Config()
    why = "variense: lost the link to /dev/powersteer-test-probe (device disconnected); reconnecting."
    s = _announcer(cfg, why, operator_input=True)
    probe = ProbeSample(t=10.0, seq=7, force_sensor=np.array([0.0, 0.0, -4.0]))
    # the controller reports both: the probe is stale, and it was in contact
    s.announce(frozenset({Reason.PROBE_STALE, Reason.PROBE_LOST_IN_CONTACT}), 10.060, object(), probe)
    assert len(s.messages) == 1, s.messages
    m = s.messages[0]
    assert m.startswith("FAULT probe sensor variense:/dev/powersteer-test-probe: no sample for 60 ms "
                        "(safety.probe_stale_s = 46 ms) while the probe touched the patient")
    assert "fixture.engage_force_n = 1 N" in m and "the robot stopped (safety.probe_lost_in_contact_stops)" in m
    assert f"Last problem: {why} " in m and "re-arm (press Enter)" in m and "cable" in m
    assert "warning" not in m and "contact compensation and the contact fixture are off until" not in m
    assert s.active == {Reason.PROBE_STALE, Reason.PROBE_LOST_IN_CONTACT}
    # the same faults in the next cycle: nothing new is said
    s.announce(frozenset({Reason.PROBE_STALE, Reason.PROBE_LOST_IN_CONTACT}), 10.062, object(), probe)
    assert len(s.messages) == 1
    # a frozen stream (samples still arrive, 10 ms old) is named as such, not as a missing sample
    s2 = _announcer(cfg, None)
    s2.announce(frozenset({Reason.PROBE_STALE, Reason.PROBE_LOST_IN_CONTACT}), 5.010, object(),
                ProbeSample(t=5.0, seq=3, force_sensor=np.zeros(3)))
    assert len(s2.messages) == 1
    assert "its readings froze (3 identical readings while the robot moved, safety.frozen_samples)" in s2.messages[0]
    assert "Last problem" not in s2.messages[0] and "(press Enter)" not in s2.messages[0]


def test_a_stale_probe_out_of_contact_is_still_the_warning():
    s = _announcer(Config(), None)
    s.announce(frozenset({Reason.PROBE_STALE}), 1.1, object(), ProbeSample(t=1.0, seq=1, force_sensor=np.zeros(3)))
    assert s.messages == ["warning probe sensor variense:/dev/powersteer-test-probe: stale (safety.probe_stale_s = "
                          "46 ms): contact compensation and the contact fixture are off until it is back"]


# ---------------------------------------------------------------------------------------- the loop's fault counter
class _World:
    """Robot state every cycle; wrist samples every 10 ms and probe samples every 20 ms of loop time from
    ``t_first`` on, except while ``muted`` (a wrist dropout)."""

    def __init__(self, cfg: Config, t_first: float) -> None:
        self.pose = np.asarray(cfg.robot.home_tcp_pose, dtype=float)
        self.t = 0.0
        self.t_first = t_first
        self.next_w = self.next_p = t_first
        self.seq = 0
        self.muted = False
        self.rng = np.random.default_rng(0)
        self.noise = np.array([0.05, 0.05, 0.05, 0.005, 0.005, 0.005])   # N, N·m: still, hands off

    def robot_state(self) -> RobotState:
        return RobotState(t=self.t, tcp_pose=self.pose.copy(), tcp_twist=np.zeros(6))

    def poll_wrist(self) -> list:
        out = []
        while self.t >= self.next_w:
            if not self.muted:
                self.seq += 1
                w = self.noise * self.rng.standard_normal(6)
                out.append(WrenchSample(t=self.next_w, seq=self.seq, wrench_sensor=w))
            self.next_w += 0.01
        return out

    def poll_probe(self) -> list:
        out = []
        while self.t >= self.next_p:
            self.seq += 1
            out.append(ProbeSample(t=self.next_p, seq=self.seq, force_sensor=0.01 * self.rng.standard_normal(3)))
            self.next_p += 0.02
        return out

    def speedl(self, twist, accel) -> None:  # noqa: ANN001
        pass

    def speed_stop(self, decel) -> None:  # noqa: ANN001
        pass


def test_the_fault_counter_starts_with_the_first_samples():
    cfg = load_config(None, ["bias.samples=20"])
    ctl = Controller(cfg.controller_params())
    world = _World(cfg, t_first=0.030)   # 15 cycles at 500 Hz before the first samples
    loop = ControlLoop(cfg, ctl, world)
    period = cfg.control.period_s
    reasons_seen: set[Reason] = set()

    def run_until(t_stop: float) -> None:
        while world.t < t_stop:
            world.t += period
            reasons_seen.update(loop.step(world.t).reasons)

    ctl.start_rebias()                   # the start-up: the rebias runs from the first cycle on
    run_until(0.028)
    assert {Reason.WRIST_STALE, Reason.PROBE_STALE} <= reasons_seen   # stale before the first samples ...
    run_until(1.0)
    assert not ctl.rebiasing and ctl.last_rebias.applied and ctl.arm()
    assert loop.stats.faults == {}       # ... and not counted
    # a real dropout after that: 60 ms without a wrist sample (safety.wrist_stale_s = 25 ms) counts once
    world.muted = True
    run_until(1.06)
    world.muted = False
    run_until(1.2)
    assert loop.stats.faults == {"wrist_stale": 1}


# ---------------------------------------------------------------------------------------- summary rates
def test_the_summary_rate_is_the_armed_windows():
    s = _session()
    s.t_armed, s.t_end = 100.0, 105.0
    s._samples_armed = {"wrist": 1000, "probe": 400}
    s._samples_end = {"wrist": 1500, "probe": 650}
    s._rate_at_stop = {"wrist": 99.0, "probe": 51.0}
    stopped = SimpleNamespace(address="dev", last_error=None, stats=SimpleNamespace(
        samples=1500, frames_bad=0, reconnects=0, errors=0, rate_hz=0.0))   # a stopped reader reads 0 Hz
    wrist = _reader_stats(stopped, *s._reader_rate("wrist"))
    probe = _reader_stats(stopped, *s._reader_rate("probe"))
    assert wrist["rate_hz"] == 100.0 and wrist["rate_over"] == "armed window"
    assert probe["rate_hz"] == 50.0
    # never armed: the rate each reader measured just before it was stopped
    s.t_armed = None
    wrist = _reader_stats(stopped, *s._reader_rate("wrist"))
    assert wrist["rate_hz"] == 99.0 and wrist["rate_over"] == "the last 1 s before the stop"


# ---------------------------------------------------------------------------------------- files before devices
def test_a_missing_calibration_file_is_refused_before_any_device(tmp_path):
    cfg = load_config(None, [f"gravity.calibration_file={tmp_path / 'nope.toml'}"])
    # devices that do not exist: a check of the devices first would refuse with exit 1 ("no device at ...")
    s = _session(cfg, wrist="robotiq-serial:/dev/powersteer-test-wrist", out_dir=tmp_path / "run", dry_run=True)
    t0 = time.monotonic()
    assert s.run() == EXIT_USAGE
    assert time.monotonic() - t0 < 1.0
    assert s.exit_reason.startswith(f"gravity.calibration_file = '{tmp_path / 'nope.toml'}': no such file")
    assert s.messages == [s.exit_reason] and s.wrist is None and s.probe is None
    assert not (tmp_path / "run").exists()


def test_a_missing_probe_correction_file_is_refused_before_any_device(tmp_path):
    cfg = load_config(None, [f"probe_correction.file={tmp_path / 'nope.npz'}"])
    s = _session(cfg, wrist="robotiq-serial:/dev/powersteer-test-wrist", out_dir=tmp_path / "run", dry_run=True)
    assert s.run() == EXIT_USAGE
    assert s.exit_reason.startswith(f"probe_correction.file = '{tmp_path / 'nope.npz'}': no such file")
    assert s.wrist is None and s.probe is None


def test_a_calibration_file_is_applied_and_said_before_the_devices(tmp_path):
    path = tmp_path / "calibration.toml"
    from powersteer.calibrate import FILE_FORMAT

    path.write_text(f'[meta]\nformat = {FILE_FORMAT!r}\n\n[gravity]\nmodel = "ten_param"\nmass_kg = 0.512\n'
                    "com_m = [-0.0125, -0.0003, -0.0704]\nforce_bias_n = [0.0, 0.0, 0.0]\n"
                    "torque_bias_nm = [0.0, 0.0, 0.0]\nzeroed_at_home = true\n", encoding="utf-8")
    cfg = load_config(None, [f"gravity.calibration_file={path}"])
    s = _session(cfg, wrist="robotiq-serial:/dev/powersteer-test-wrist", out_dir=tmp_path / "run", dry_run=True)
    assert s.run() == EXIT_STARTUP              # then the (missing) devices are refused
    assert s.messages[0] == (f"gravity calibration loaded from {path} (gravity.calibration_file): model ten_param, "
                             "tool mass 0.512 kg, centre of mass (-12.5, -0.3, -70.4) mm in the sensor frame")
    assert "no device at /dev/powersteer-test-wrist" in s.exit_reason
    assert s.cfg.gravity.mass_kg == 0.512 and s.controller.cfg.gravity.mass_kg == 0.512


# ---------------------------------------------------------------------------------------- reader messages
class _DeniedReader(SerialReader):
    kind = "testdev"
    hint = "is the sensor plugged in?"

    def _make_decoder(self):  # noqa: ANN202
        from powersteer.protocols.loadcell import LoadcellDecoder

        return LoadcellDecoder()

    def _open_port(self) -> None:
        raise PermissionError(errno.EACCES, "Permission denied", self.device)

    def _sample(self, t, seq, frame):  # noqa: ANN001, ANN202
        return None


def test_a_denied_serial_open_names_the_dialout_group_and_is_logged_once(caplog):
    from powersteer.config import DevicesConfig

    dev = DevicesConfig(reader_backoff_initial_s=0.005, reader_backoff_max_s=0.01)
    r = _DeniedReader("/dev/powersteer-test-tty", 9600, dev)
    with caplog.at_level(logging.WARNING, logger="powersteer.devices"):
        r.start()
        t_end = time.monotonic() + 5.0
        while r.stats.errors < 5 and time.monotonic() < t_end:
            time.sleep(0.005)
        r.stop()
    msg = r.last_error
    assert msg.startswith("testdev: cannot open /dev/powersteer-test-tty ([Errno 13] Permission denied: "
                          "'/dev/powersteer-test-tty'): permission denied. Serial devices belong to the 'dialout' "
                          "group: add your user to it (as root: usermod -aG dialout <user>")
    assert "udev rule" in msg and "plugged in" not in msg
    assert r.stats.errors >= 5                        # every attempt is counted ...
    logged = [rec.getMessage() for rec in caplog.records if rec.name == "powersteer.devices"]
    assert logged == [msg]                            # ... and said once


def test_other_open_errors_keep_the_devices_hint():
    r = _DeniedReader("/dev/powersteer-test-tty", 9600)
    text = r._open_error(FileNotFoundError(errno.ENOENT, "No such file or directory"))
    assert text.endswith("; is the sensor plugged in?") and "dialout" not in text


def test_the_no_sample_start_up_message_has_one_full_stop(tmp_path):
    import socket

    with socket.socket() as sock:          # a port nobody listens on: the reader's connection is refused
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    cfg = load_config(None, ["run.first_sample_timeout_s=0.3"])
    s = _session(cfg, wrist=f"robotiq-tcp:127.0.0.1:{port}", probe="none", out_dir=tmp_path / "run", dry_run=True)
    assert s.run() == EXIT_STARTUP
    assert s.exit_reason.startswith(f"wrist sensor robotiq-tcp:127.0.0.1:{port}: no sample within 0.3 s "
                                    f"(run.first_sample_timeout_s): robotiq-tcp: cannot open 127.0.0.1:{port} (")
    assert s.exit_reason.endswith("with the sensor connected? Is it powered, connected and streaming?")
    assert "?." not in s.exit_reason


@pytest.mark.parametrize(("why", "joined"), [
    ("robotiq-tcp: cannot open h:1 (refused); is the robot reachable?", "is the robot reachable? Is it"),
    ("nothing received from /dev/ttyACM0", "from /dev/ttyACM0. Is it"),
    ("lost the link (x); reconnecting.", "reconnecting. Is it"),
])
def test_the_no_sample_message_has_one_full_stop(why, joined):
    assert (_sentence(why) + " Is it").endswith(joined)
    assert "?." not in _sentence(why) and ".." not in _sentence(why)
