"""Parameter sections of the hardware side: sensor links (``devices``), ``powersteer run`` (``run``),
recording (``record``) and ``powersteer calibrate`` (``calibration``).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from powersteer.core.schema import F, Section, Vec3

__all__ = [
    "CalibrationParams",
    "RecordParams",
    "DevicesParams",
    "RunParams",
]


# --------------------------------------------------------------------------------------------
# Calibration (powersteer calibrate bias | gravity)
# --------------------------------------------------------------------------------------------
class CalibrationParams(Section):
    poses: int = F(32, "SPEC §3.3: the seed drove K = 32 static poses", ge=3, le=1000)
    samples_per_pose: int = F(1000, "SPEC §3.3: 1000 samples averaged per pose", ge=1, le=1_000_000)
    settle_s: float = F(
        2.0, "literature.md §6.2: KTH force_torque_tools waits 2 s after each move before measuring", ge=0.0, le=60.0
    )
    holdout: int = F(
        4, "poses left out of the fit to validate it (literature.md §6.2 'plus held-out poses'; assumed 4 of 32)",
        ge=0, le=100,
    )
    max_tilt_deg: float = F(
        60.0,
        "largest tilt of the probe away from straight down; wide tilts condition the fit (literature.md §6.2: "
        "directions well spread over the sphere) and 60 deg stays clear of the UR5's wrist limits (assumed)",
        gt=0.0, le=90.0,
    )
    spin_deg: float = F(
        30.0, "the tool also turns about its own axis by up to +-this from pose to pose, so joint 6 (and a "
        "cable's twist) varies too (assumed)", ge=0.0, le=180.0,
    )
    pivot_tcp_m: Vec3 = F(
        (0.0, 0.0, -0.2),
        "tilts turn the tool about this point (TCP frame): the wrist-sensor origin (frames.wrist_origin_tcp_m), "
        "so the flange stays near the home pose",
    )
    speed: float = F(
        0.1, "moveL speed, m/s (the twin takes it as rad/s for rotations too): slow, below ISO 10218's reduced "
        "speed 0.25 m/s (literature.md §4.3)", gt=0.0, le=0.25,
    )
    accel: float = F(0.5, "moveL acceleration, m/s² (assumed)", gt=0.0, le=5.0)
    still_linear_mps: float = F(0.002, "the robot counts as still when its TCP moves slower than this (assumed)",
                                gt=0.0)
    still_angular_rps: float = F(0.01, "... and turns slower than this (assumed)", gt=0.0)
    still_poll_s: float = F(0.1, "while not still, look again after this long (assumed)", gt=0.0)
    still_timeout_s: float = F(10.0, "give up when the robot is not still this long after the settle time "
                               "(assumed)", gt=0.0)
    max_drift_force_n: float = F(
        0.1, "stillness of a pose's readings: the mean of its second half of samples may differ from the first "
        "half's by at most this (creep, a touch; about 10x the half-mean noise of 1000 samples; assumed)", gt=0.0,
    )
    max_drift_torque_nm: float = F(0.01, "as max_drift_force_n for torques (assumed)", gt=0.0)
    drift_sigmas: float = F(
        4.0, "... plus this many standard errors of that difference (2 std / sqrt(N)), so that few samples "
        "with white noise pass (assumed)", ge=0.0,
    )
    pose_retries: int = F(1, "a pose whose readings fail the stillness checks is measured again this often "
                          "before the calibration stops (assumed)", ge=0, le=10)
    read_timeout_factor: float = F(
        2.0, "reading N samples may take this many times N / sensors.wrist_rate_hz, plus read_timeout_extra_s "
        "(assumed)", ge=1.0
    )
    read_timeout_extra_s: float = F(1.0, "see read_timeout_factor: the time the first sample may take (assumed)",
                                    gt=0.0)
    unexplained_ratio: float = F(
        3.0,
        "a residual RMS above this many times the noise floor (the per-pose standard error of the mean) is "
        "reported as a pose-dependent load the gravity model cannot explain, e.g. cable drag (SPEC §3.3; "
        "assumed)",
        gt=1.0,
    )
    force_resolution_n: float = F(
        0.01, "Robotiq stream resolution 0.01 N (protocols.md §2.2): the noise floor includes its rounding, "
        "resolution/sqrt(12) per pose mean", ge=0.0,
    )
    torque_resolution_nm: float = F(0.001, "Robotiq stream resolution 0.001 N·m (protocols.md §2.2)", ge=0.0)
    identify_mount: bool = F(
        False, "also identify the wrist sensor's mounting rotation from the forces (literature.md §6.1, Bagge "
        "Carlson 2019) and compare it with frames.wrist_zyx_rad (SPEC §3.2 welcomes it)",
    )
    mount_tolerance_deg: float = F(
        1.0, "an identified mount further than this from frames.wrist_zyx_rad is reported (assumed; with "
        "the seed's noise the fit resolves ~0.1-0.4 deg, worst about the tool axis)", gt=0.0,
    )
    out_dir: str = F("calibration", "reports go to a time-stamped folder under this one")



# --------------------------------------------------------------------------------------------
# Recording and analysis
# --------------------------------------------------------------------------------------------
class RecordParams(Section):
    chunk_size_bytes: int = F(
        65536,
        "MCAP chunk size: 64 KiB holds ~0.1 s of the loop's ~5 topics at 500 Hz, so a killed run loses "
        "little (mcap's default 1 MiB would hold ~2 s)",
        ge=1024,
        le=64 * 1024 * 1024,
    )
    flush_interval_s: float = F(
        0.5, "flush the open chunk to the file at least this often in log time (crash safety: <= 1 s)",
        gt=0.0, le=1.0,
    )
    compression: Literal["zstd", "lz4", "none"] = F(
        "zstd", "MCAP chunk compression; zstd is what Foxglove and the mcap CLI write by default"
    )
    encoding: Literal["json", "cdr"] = F(
        "json", "message encoding of the log (issue 19): 'json' (JSON messages, JSON schemas; every float exact) or "
        "'cdr' (ROS 2 CDR with ros2msg schemas, which Foxglove reads natively: ~3x smaller, ~3x cheaper to write)",
    )
    cdr_float32: bool = F(
        True, "with encoding = 'cdr': vectors of floats as float32 (7 significant digits: 0.1 um at 1 m, 1e-5 N at "
        "100 N, beyond every sensor's resolution); times and scalars stay float64",
    )
    message_index: bool = F(
        True, "write MCAP message indexes after each chunk (16 bytes per message, uncompressed: a third of a CDR "
        "log); without them readers seek by chunk (the chunk index stays) and read_log needs none",
    )
    robot_joints: bool = F(
        True, "write the robot's joint positions and velocities in /robot/state when its source reports them; 12 "
        "doubles at 500 Hz are 30 % of a long exam's CDR log (127 vs 98 MB per 30 minutes, measured with "
        "benchmarks/exam_soak.py --blocks 3), so the long-exam recording leaves them out",
    )
    truth_every: int = F(
        1, "write the twin's /truth every this-many cycles (1: every cycle; the exam writes it at 50 Hz); commands "
        "and sensor samples are always written whole", ge=1, le=1000,
    )



# --------------------------------------------------------------------------------------------
# Device links (wire parameters of the sensor protocols)
# --------------------------------------------------------------------------------------------
class DevicesParams(Section):
    robotiq_stream_port: int = F(63351, "protocols.md §2.1: the Robotiq URCap streams ASCII tuples on TCP 63351",
                                 ge=1, le=65535)
    robotiq_command_port: int = F(63350, "protocols.md §2.1: the URCap accepts 'SET ZRO' on TCP 63350 "
                                  "(remote access unconfirmed)", ge=1, le=65535)
    robotiq_serial_baud: int = F(19200, "protocols.md §2.2: FT-150/300 Modbus RTU is 19200 8N1", gt=0)
    robotiq_slave_id: int = F(9, "protocols.md §2.2: the FT sensor's Modbus slave id is 9", ge=1, le=247)
    robotiq_jam_bytes: int = F(
        50, "protocols.md §2.2: stop the RTU stream with a series of 0xFF, 'for about 0.5s (50 times)'", ge=1
    )
    variense_port: str = F("/dev/ttyACM0", "SPEC §2: the FSE103 enumerates as /dev/ttyACM0 (USB CDC-ACM)")
    variense_baud: int = F(9600, "protocols.md §3: CDC-ACM, so nominal; every public client opens it at 9600", gt=0)
    variense_layout: Literal["auto", "public", "seed"] = F(
        "auto", "protocols.md §3: public 20-byte (0x0D 0x14 ...) vs the seed's 18-byte frame; which one the unit "
        "sends is unconfirmed, so detect it"
    )
    variense_discard_after_command: int = F(
        5, "protocols.md §3: frames after a 'z'/'f'/'r' command are transient; h-khalili's driver drops 5", ge=0
    )
    loadcell_baud: int = F(9600, "Arduino Serial.begin(9600), the common sketch default (assumed; not in the seed)",
                           gt=0)
    loadcell_adc_reference_v: float = F(5.0, "Arduino Uno ADC reference 5 V (seed §3.B.2)", gt=0.0)
    loadcell_adc_max_count: int = F(1023, "10-bit ADC full scale (SPEC §2)", ge=1)
    ur_dashboard_port: int = F(29999, "protocols.md §1.9: UR dashboard server (ur_rtde hard-codes it)", ge=1, le=65535)
    ur_primary_port: int = F(30001, "protocols.md §1.9: primary interface, accepts URScript", ge=1, le=65535)
    ur_secondary_port: int = F(30002, "protocols.md §1.9: secondary interface, accepts URScript", ge=1, le=65535)
    ur_realtime_port: int = F(
        30003, "protocols.md §1.8/§1.9: real-time interface; ur_rtde's ScriptClient uploads its control script here",
        ge=1, le=65535,
    )
    ur_rtde_port: int = F(30004, "protocols.md §1.1: RTDE (ur_rtde hard-codes it)", ge=1, le=65535)
    ur_connect_timeout_s: float = F(
        5.0, "deadline of each step of the UR pre-connect probe (TCP connect, dashboard banner, RTDE reply, first "
        "data package); ur_rtde's own RTDE read deadline is 2.5 s (protocols.md §1.7), so a live robot answers "
        "well within it (assumed)", gt=0.0, le=120.0,
    )
    ur_watchdog_min_hz: float = F(
        10.0, "ur_rtde setWatchdog(min_frequency=10.0) default (protocols.md §1.8): no RTDE command input for "
        "0.1 s stops the control script and the robot", gt=0.0, le=500.0,
    )
    ur_state_read_attempts: int = F(
        3, "robot_state reads the RTDE timestamp before and after the state's fields (ur_rtde's getters lock the "
        "received state one field at a time, so a packet can land between two of them) and reads again when it "
        "changed: at most this many reads; at 500 Hz a read of ~50 us rarely straddles a packet (assumed), so the "
        "last read is kept as it is", ge=1, le=10,
    )
    ur_idle_keepalive_fraction: float = F(
        0.5, "while no speedL is in force (set-up, home and calibration moves, waits between them) a background "
        "thread of URRobot kicks the watchdog once the last command or kick is this fraction of the watchdog period "
        "old; half the period, as the start-up's own waits feed it. While speedL streams only the loop feeds it, so "
        "a stalled loop still stops the robot (assumed); 0 turns the keeper off", ge=0.0, lt=1.0,
    )
    ur_move_timeout_s: float = F(
        60.0, "URRobot.movel/movej give up (stopL, DeviceError) after this long; a calibration move of ~1 m at "
        "0.05 m/s takes 20 s (assumed)", gt=0.0,
    )
    ur_emulator_eseries_version: str = F(
        "5.11.1.108318", "URControl/PolyScope version the UR emulator reports as e-Series (the version "
        "protocols.md §1.7 tested ur_rtde 1.6.5 against)", pattern=r"^\d+\.\d+\.\d+\.\d+$",
    )
    ur_emulator_cb3_version: str = F(
        "3.15.7.106331", "URControl/PolyScope version the UR emulator reports as CB3 (protocols.md §1.7: 3.15.7)",
        pattern=r"^\d+\.\d+\.\d+\.\d+$",
    )
    ur_emulator_program_stop_decel_mps2: float = F(
        10.0, "TCP deceleration of the UR emulator when a program stops (watchdog 'stop', stopScript, dashboard "
        "stop); equals ur_rtde's speedStop default a = 10 m/s² (assumed)", gt=0.0, le=150.0,
    )
    loadcell_gain_n_per_count: float = F(
        -0.048828125,
        "healthy-cell calibration: -(5 V / 1024 counts) / (0.1 V/N amplified sensitivity, twin.loadcell, assumed); "
        "negative because compression (probe pushed into the patient) is -z along the cell's axis and raises the "
        "output (SPEC §2); calibrate on the real cell",
    )
    loadcell_offset_counts: float = F(
        512.0, "count at zero load: mid-scale 2.5 V rest of a healthy cell (twin.loadcell.healthy_rest_v, assumed)"
    )
    loadcell_stuck_max_counts: int = F(
        1, "SPEC §2: the seed's saturated cell moved by one ADC bit (~0.005 V) under compression", ge=0
    )
    loadcell_response_tolerance: float = F(
        0.3, "a usable cell's response to a known load change is within ±30 % of the calibration (assumed)",
        gt=0.0, lt=1.0,
    )
    loadcell_min_check_counts: int = F(
        10, "a response check needs an expected change of at least 10 counts to judge (assumed)", ge=2
    )
    loadcell_pinned_samples: int = F(
        50, "output at 0 or full scale for 50 samples in a row (1 s at 50 Hz) = pinned, unusable (assumed)", ge=2
    )
    robotiq_echo_timeout_s: float = F(
        1.0, "wait for the start-stream echo (11 + 8 bytes at 19200 baud take ~10 ms; assumed)", gt=0.0
    )
    robotiq_jam_settle_s: float = F(
        0.1, "pause after the 0xFF jam before flushing and writing the start command (assumed)", ge=0.0
    )
    robotiq_info_timeout_s: float = F(
        0.4, "wait for each reply to the Modbus reads of the serial number, production year and firmware version "
        "at start (ros-industrial/robotiq rq_sensor_com.cpp waits up to 100 x 4 ms for a function-3 reply)", gt=0.0
    )
    robotiq_emulator_serial_number: str = F(
        "EMU-0001", "serial number the Robotiq serial emulator reports in registers 510-513, in the form "
        "rq_sensor_com.cpp prints ('%c%c%c-%.4lu'); 'EMU' marks an emulated sensor (assumed)",
        pattern=r"^[!-~]{3}-\d{4,10}$",
    )
    robotiq_emulator_production_year: int = F(
        2020, "production year the Robotiq serial emulator reports in register 514 (assumed)", ge=0, le=65535
    )
    robotiq_emulator_firmware_version: str = F(
        "FTS-3.0.2", "firmware version the Robotiq serial emulator reports in registers 500-502, in the form "
        "rq_sensor_com.cpp prints ('%c%c%c-%u.%u.%u'; its sensor detection wants an 'F' first; the version "
        "number is assumed)", pattern=r"^[!-~]{3}-\d{1,3}\.\d{1,3}\.\d{1,3}$",
    )
    reader_silence_timeout_s: float = F(
        1.0, "no frame for this long = a dropout: report it and reconnect (DESIGN.md's example message says "
        "2.0 s; 1.0 s is 100 wrist periods and reports within 2 s)", gt=0.0,
    )
    reader_read_timeout_s: float = F(
        0.05, "longest a reader thread blocks in one read, so stop() and commands are served quickly (assumed)",
        gt=0.0,
    )
    reader_connect_timeout_s: float = F(2.0, "TCP connect timeout (assumed)", gt=0.0)
    reader_backoff_initial_s: float = F(0.1, "first reconnect delay, doubled per failure (assumed)", gt=0.0)
    reader_backoff_max_s: float = F(2.0, "longest reconnect delay (assumed)", gt=0.0)
    reader_table_capacity: int = F(
        1024, "rows kept per sensor: ~10 s at 100 Hz, far more than one control cycle needs (assumed)", ge=2
    )
    reader_rate_window_s: float = F(1.0, "the measured rate counts frames over this window (assumed)", gt=0.0)


# --------------------------------------------------------------------------------------------
# The main job on real (or emulated) hardware: `powersteer run`
# --------------------------------------------------------------------------------------------
class RunParams(Section):
    rate_tolerance: float = F(
        0.2, "start-up check: each sensor's measured rate within +-20 % of sensors.*_rate_hz (assumed)",
        gt=0.0, lt=1.0,
    )
    first_sample_timeout_s: float = F(
        3.0, "start-up check: each sensor's first sample within 3 s of opening it (3 reader silence periods; "
        "assumed)", gt=0.0, le=60.0,
    )
    rebias_timeout_factor: float = F(
        2.0, "the rebias must finish within this many times bias.samples at the slower sensor's rate, plus "
        "first_sample_timeout_s (assumed)", ge=1.0,
    )
    robotiq_zero: bool = F(True, "SPEC §3.1: the seed sent the Robotiq's own zero command before averaging")
    rebias_settle_timeout_s: float = F(
        1.0, "in-run rebias (r + Enter): wait at most this long for the robot to stop (below "
        "analysis.stop_speed_mps and calibration.still_angular_rps) and the inputs to be healthy before refusing; "
        "the slew-limited stop from the 0.25 m/s speed cap takes 0.1 s at safety.max_linear_accel_mps2 = "
        "2.5 m/s², this is 10x that (assumed)", gt=0.0, le=60.0,
    )
    rebias_home_tilt_deg: float = F(
        2.0, "in-run rebias without a gravity calibration (gravity.calibration_file) only within this angle of the "
        "home orientation's gravity direction: a plain average at a tilt theta builds m g 2 sin(theta/2) of the "
        "tool's weight into the offset, 0.16 N at 2 deg for the seed's 0.48 kg (SPEC §3.3): a sixth of the "
        "deadband eta_xy = 0.95 N (SPEC §3.6) and half the wrist noise sigma 0.33 N (twin.wrist.noise_std; "
        "assumed)", gt=0.0, le=90.0,
    )
    home_speed_mps: float = F(0.05, "moveL to the home pose at 5 cm/s (a slow, supervised move; assumed)",
                              gt=0.0, le=0.25)
    home_accel_mps2: float = F(0.5, "moveL acceleration to the home pose (assumed)", gt=0.0, le=5.0)
    status_interval_s: float = F(0.25, "live status line on stderr 4 times per second (assumed)", gt=0.0)
    phase_lock: bool = F(
        True, "nudge the loop's deadlines so that wrist samples arrive just before a cycle (fixed rate kept; "
        "cuts the sample-to-command latency, SPEC §3.4 upsampling)",
    )
    phase_lead_s: float = F(
        0.0004, "phase lock target: a wrist sample arrives this long before the next deadline (covers thread "
        "wake-up jitter of ~0.1 ms; assumed)", ge=0.0,
    )
    phase_gain: float = F(
        0.1, "phase lock: fraction of the phase error corrected per wrist sample (a slow first-order loop; "
        "assumed)", gt=0.0, le=1.0,
    )
    probe_check: Literal["refuse", "warn", "off"] = F(
        "refuse", "start-up press check of a load-cell probe (issue 18; powersteer.probe_check): the robot presses "
        "the probe on the surface below home (hands off) with the wrist sensor as the reference; a cell that does "
        "not respond (stuck: the seed's saturated cell moved one ADC bit, SPEC §2) blinds the contact "
        "compensation, the contact fixture and safety.probe_force_limit_n, so the run refuses to arm ('warn': it "
        "says so and arms; 'off': no press)",
    )
    probe_press_force_n: float = F(
        10.0, "press check: the guarded press stops when the wrist feels this force along the probe axis (the "
        "palpation force, twin.scenario.palpation_force_n; 200 counts of a healthy cell, "
        "devices.loadcell_gain_n_per_count)", gt=0.0, le=40.0,
    )
    probe_press_speed_mps: float = F(
        0.01, "press check: descent speed along the probe axis; at 1 cm/s a 20 ms sensing-and-stop delay adds "
        "0.2 mm, 0.6 N on a 3000 N/m phantom (twin.phantom.stiffness_n_per_m; press on a phantom or foam, not a "
        "hard table; assumed)", gt=0.0, le=0.05,
    )
    probe_press_travel_m: float = F(
        0.12, "press check: the probe descends at most this far; nothing felt by then is 'no press' (home is "
        "10 cm above the phantom surface, twin.phantom.surface_z_m; assumed)", gt=0.0, le=0.5,
    )
    probe_press_baseline_s: float = F(
        0.5, "press check: hands-off readings averaged before the press (25 samples of a 50 Hz cell; assumed)",
        gt=0.0,
    )
    probe_press_hold_s: float = F(
        0.5, "press check: readings under the press compared with the baseline "
        "(LoadCellHealth.check_response; 25 samples of a 50 Hz cell; assumed)", gt=0.0,
    )
    probe_press_timeout_s: float = F(
        20.0, "press check by hand (powersteer check probe without --robot): wait this long for the operator's "
        "press (assumed)", gt=0.0,
    )
    # -- real-time scheduling of the loop (issue 19; powersteer.session.realtime)
    realtime_priority: int = F(
        80, "SCHED_FIFO priority of the control loop's thread and the threads it starts (the sensor readers, "
        "the recorder's callers); 0 = normal scheduling. ur_rtde's real-time setup example runs its receive and "
        "control threads at 90 and 85 (run.rtde_*_priority): the loop sits just below the RTDE threads it waits "
        "on, above everything at normal priority (a browser, a viewer); where the process may not use "
        "SCHED_FIFO the run says so once and goes on at normal priority", ge=0, le=99,
    )
    rtde_receive_priority: int = F(
        90, "SCHED_FIFO priority ur_rtde gives its receive thread (rt_priority; ur_rtde's real-time setup "
        "example uses 90 receive / 85 control); used only where run.realtime_priority > 0 is in force "
        "(ur_rtde 1.6.5 sets it only on a PREEMPT_RT kernel; otherwise its threads inherit the loop's)",
        ge=1, le=99,
    )
    rtde_control_priority: int = F(
        85, "SCHED_FIFO priority of ur_rtde's control thread (rt_priority; ur_rtde's real-time setup example)",
        ge=1, le=99,
    )
    cpu_affinity: tuple[Annotated[int, Field(ge=0)], ...] = F(
        (), "CPUs the loop's thread (and the threads it starts) may run on, e.g. [1] on a PC with an isolated "
        "core (isolcpus); empty = any CPU (the default scheduler placement; assumed)",
    )
    lock_memory: bool = F(
        False, "mlockall(MCL_CURRENT | MCL_FUTURE) before the loop runs, so no page fault stalls a cycle (the "
        "PREEMPT_RT HOWTO's memory locking); off by default: it pins the whole Python process (numpy, MuJoCo, "
        "hundreds of MB) and an unprivileged user's RLIMIT_MEMLOCK (8 MB) refuses it (assumed)",
    )
