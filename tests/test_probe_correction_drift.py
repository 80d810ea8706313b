"""Issue 7 acceptance on the twin: the seed's networks fit the same day and fail the next; the linear
calibration with a hysteresis inverse, re-fitted online, survives the drift; palpation with it on the
compliant housing is as stable as with a healthy sensor."""

import numpy as np
import pytest

from powersteer.analysis.metrics import lift_off_events
from powersteer.config import Config, config_from_dict
from powersteer.correction.data import collect_on_twin, load_pairs, save_pairs
from powersteer.correction.evaluate import drift_test
from powersteer.correction.io import save_correction
from powersteer.record import read_log
from powersteer.sim import run_sim


@pytest.fixture(scope="module")
def report():
    cfg = Config()
    # fewer epochs than the default 200 keep the file fast; early stopping rarely triggers on 6600 samples
    cfg.probe_correction.network.max_epochs = 15
    day0 = collect_on_twin(cfg, day=0, seed=0)   # 6600 pairs each, SPEC §4
    day1 = collect_on_twin(cfg, day=1, seed=1)
    rep = drift_test(cfg, day0, day1)
    print("\n" + rep.table())
    return rep, day0, day1


def test_pairs_are_the_physics_and_files_round_trip(report, tmp_path):
    _, day0, _ = report
    assert len(day0) == 6600 and day0.day == 0
    # the wrist sensor (hand off the tool) sees the same force as the physics, within its noise
    ok = np.all(np.isfinite(day0.reference_sensor), axis=1)    # none before the first wrist sample
    assert ok.sum() >= len(day0) - 2
    err = day0.reference_sensor[ok] - day0.truth_sensor[ok]
    assert np.sqrt(np.mean(err**2, axis=0)).max() < 0.6
    assert np.abs(day0.truth_sensor).max() > 12.0
    p = save_pairs(day0, tmp_path / "d0.npz")
    back = load_pairs(p)
    np.testing.assert_array_equal(back.reading_sensor, day0.reading_sensor)
    assert back.meta == day0.meta


def test_seed_network_fits_the_same_day_and_fails_the_next(report):
    rep, _, _ = report
    n = rep.numbers["network"]
    assert min(n["validation_correlation"]) >= 0.94                 # seed: 0.945 / 0.981 / 0.998
    same, nxt = np.array(n["same_day_rmse_n"]), np.array(n["next_day_rmse_n"])
    assert np.all(nxt > 1.5 * same), (same, nxt)                     # visibly worse on every axis
    assert np.all(nxt > 1.0)


def test_linear_hysteresis_with_online_refit_survives_the_drift(report):
    rep, _, _ = report
    num = rep.numbers
    same = np.array(num["linear"]["same_day_rmse_n"])
    nxt = np.array(num["linear_online"]["next_day_rmse_n"])
    net_nxt = np.array(num["network"]["next_day_rmse_n"])
    assert np.all(nxt <= 1.5 * same), (same, nxt)
    assert np.all(nxt < net_nxt), (nxt, net_nxt)
    assert np.all(same <= np.array(num["network"]["same_day_rmse_n"]))   # better the same day too
    # without the re-fit the linear map fails the next day as well: the re-fit is what survives the drift
    assert np.any(np.array(num["linear"]["next_day_rmse_n"]) > 1.5 * same)


def _palpation(cfg, out):
    """Contact force (truth) in the palpation hold — after the press settles, before the scripted lift, from
    the scenario's timing — its mean, sigma and lift-offs."""
    run_sim(cfg, "palpation", out_dir=out, plots=False, snapshot=False)
    tr = read_log(out / "log.mcap")["/truth"]
    t = np.asarray(tr.t, float)
    f = np.asarray(tr["probe_force_base"], float)
    a, p = cfg.analysis, cfg.twin.scenario
    t_start = float(t[np.argmax(np.asarray(tr["segment"]) != "held")])
    gap = cfg.robot.home_tcp_pose[2] - cfg.twin.phantom.surface_z_m
    t_d = t_start + p.settle_s + (gap - p.stop_above_m) / p.descend_speed_mps   # the hand starts pressing
    w0, w1 = t_d + p.press_settle_s, t_d + p.press_settle_s + p.palpation_hold_s
    fn = np.linalg.norm(f, axis=1)[(t >= w0) & (t <= w1)]
    lifts = lift_off_events(t, f, a.contact_force_n, a.lift_off_force_n, (w0, w1)).size
    return float(fn.mean()), float(fn.std(ddof=1)), int(lifts)


def test_palpation_on_the_compliant_housing_with_the_correction(report, tmp_path):
    rep, _, _ = report
    # a 100-sample rebias as in tests/test_sim_closed_loop.py (with the default 500 the healthy run itself
    # bounces in the hold on this twin: 11 lift-offs; not a probe-correction matter)
    cfg = config_from_dict({"bias": {"samples": 100}})
    h_mean, h_std, h_lifts = _palpation(cfg, tmp_path / "healthy")
    corr_file = save_correction(rep.linear, tmp_path / "linear_day0.npz")
    cfg.twin.probe.mode = "compliant"
    c_mean, c_std, c_lifts = _palpation(cfg, tmp_path / "raw")            # no correction: for the record
    cfg.probe_correction.file = str(corr_file)
    k_mean, k_std, k_lifts = _palpation(cfg, tmp_path / "corrected")
    print(f"\npalpation hold, contact force mean / sigma (N), lift-offs: healthy {h_mean:.2f} / {h_std:.2g}, "
          f"{h_lifts}; compliant raw {c_mean:.2f} / {c_std:.2g}, {c_lifts}; compliant + correction "
          f"{k_mean:.2f} / {k_std:.2g}, {k_lifts}")
    assert k_lifts == 0
    # the healthy run's hold is pinned by the contact fixture (sigma ~1e-8 N), so 1.5 x of it is floored at
    # the probe sensor's own noise (the norm of its per-axis sigma): no correction holds steadier than that
    floor = float(np.linalg.norm(cfg.twin.probe.noise_std_n))
    assert k_std <= 1.5 * max(h_std, floor), (k_std, h_std, floor)
    assert abs(k_mean - h_mean) < abs(c_mean - h_mean)    # the correction brings the held force back


def _hands_off_contact(cfg, seconds):
    """A sim run: rebias, arm, the palpation press; at the hold the hand lets go and the probe rests on the
    phantom. The controller's hands-off signal is the twin's grip (probe_correction.online.hands_off =
    'external'). Returns per probe sample after letting go: time (s), corrected probe force and true
    contact force (base frame, N)."""
    from powersteer.core.controller import Controller
    from powersteer.correction.io import attach_probe_correction
    from powersteer.loop import ControlLoop
    from powersteer.twin import Twin
    from powersteer.twin.operator import HandIntent

    tw = Twin(cfg, "palpation", seed=0)
    tw.hold_scenario()
    ctl = Controller(cfg.controller_params())
    attach_probe_correction(ctl, cfg)
    loop = ControlLoop(cfg, ctl, tw, None, None)

    def tick():
        tw.advance(cfg.control.period_s)
        ctl.hands_off = not tw.operator.grip
        loop.step(tw.time)

    ctl.start_rebias()
    while ctl.rebiasing:
        tick()
    assert ctl.arm()
    tw.start_scenario()
    p = cfg.twin.scenario
    gap = cfg.robot.home_tcp_pose[2] - cfg.twin.phantom.surface_z_m
    while tw.scenario_time < p.settle_s + (gap - p.stop_above_m) / p.descend_speed_mps + p.press_settle_s:
        tick()
    tw.set_hand_intent(HandIntent(grip=False))
    t0, rows, seq = tw.time, [], None
    while tw.time < t0 + seconds:
        tick()
        if ctl._probe_seq != seq:
            seq = ctl._probe_seq
            rows.append((tw.time - t0, *ctl.last_probe_unfiltered_base, *tw.truth_record()["probe_force_base"]))
    r = np.array(rows)
    return r[:, 0], r[:, 1:4], r[:, 4:7]


def _error_per_second(t, est, truth):
    e = np.linalg.norm(est - truth, axis=1)
    return np.array([np.sqrt(np.mean(e[(t >= a) & (t < a + 1.0)] ** 2)) for a in range(int(t[-1]))])


def test_online_refit_in_the_live_controller_recovers_the_same_day_error_after_a_day_change(report, tmp_path):
    rep, _, _ = report
    path = save_correction(rep.linear, tmp_path / "linear_day0.npz")
    cfg = config_from_dict({"bias": {"samples": 100}, "twin": {"probe": {"mode": "compliant"}},
                            "probe_correction": {"file": str(path), "online": {"hands_off": "external"}}})
    day0 = _hands_off_contact(cfg, 4.0)                                # day 0, the day-0 fit as it is
    same = _error_per_second(*day0)
    same_day = float(np.median(same))
    cfg.twin.probe.compliant.day = 1
    fixed = _error_per_second(*_hands_off_contact(cfg, 2.0))          # next day, no re-fit
    cfg.probe_correction.online.enabled = True
    day1 = _hands_off_contact(cfg, 6.0)                                # next day, re-fitted while hands off
    onl = _error_per_second(*day1)
    print(f"\nhands-off contact, corrected-force error (N, RMS of |error| per second): same day {np.round(same, 2)}; "
          f"next day fixed {np.round(fixed, 2)}; next day online {np.round(onl, 2)}")
    # hands off, the probe resting on the phantom: the corrected contact force holds the robot still (no
    # ratchet into the phantom: a noisy or over-reading correction walks it down through the deadband)
    for (t, _, truth), t_from in ((day0, 0.0), (day1, 3.0)):
        fn = np.linalg.norm(truth, axis=1)[t >= t_from]
        assert np.ptp(fn) < 0.5, (t_from, fn.min(), fn.max())
    assert np.all(fixed > 2.0 * same_day)                              # the drift breaks the fixed fit
    assert onl[0] > 1.5 * same_day                                     # the re-fit starts from it
    # the re-fit converges: from the 4th second on the error is under 3x its same-day level and in the last
    # second within the 1.5x (seed filter: 0.37, 0.19 N vs same-day 0.36 N; the default filter holds
    # the same-day contact quieter, 0.12 N, and the re-fit reaches 0.32, 0.15 N)
    assert np.all(onl[3:] <= 3.0 * same_day) and onl[-1] <= 1.5 * same_day, (onl, same_day)
