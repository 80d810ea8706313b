"""The digital twin: UR5 with the probe tool, a sprung phantom, a hand, sensors, an emulated UR controller.

The control loop drives it like the real robot::

    twin = Twin(cfg, scenario="circles", seed=0)
    while twin.time < twin.duration:
        state = twin.robot_state()
        wrist = twin.poll_wrist(); probe = twin.poll_probe()
        twin.speedl(controller(state, wrist, probe), cfg.robot.speedl_accel_mps2)
        twin.advance(cfg.control.period_s)

Time is simulation time. Physics runs at ``twin.physics.timestep_s`` in fixed ``mujoco.mj_step``
calls; the emulated UR controller runs every ``period`` (500 Hz e-Series / 125 Hz CB3), acts on a
streamed speedl ``twin.robot.speedl_dead_cycles`` cycles after it arrived, and sets the joint
servo's reference velocity and feed-forward (and optional integral term), which the drives ramp to
over the cycle's physics steps (``twin.robot.setpoint_interpolation``); gravity of the arm and
payload is compensated through the joints (MuJoCo ``actuatorgravcomp``), as a UR controller holds
its payload. Each sensor samples the instantaneous state at its instants k / rate (on the physics
step there) and delivers each sample, stamped with its arrival time, ``latency_s`` later.
``robot_state()`` and the hand's spring use the kinematics computed by the latest physics step,
i.e. of the state one physics step (0.5 ms) old, as RTDE reports the last controller cycle. The
hand's wrench is evaluated once per controller cycle, at its start, and held over its physics
steps; :meth:`Twin.truth` at a cycle boundary reports the wrench of the cycle starting there (the
one a sample taken there feels).

Sign conventions: see :mod:`powersteer.twin.sensors` (every sensor reads the wrench the distal side
exerts on it; the probe sensor therefore reads the patient's force on the probe).
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING

import mujoco
import numpy as np

if TYPE_CHECKING:  # the root schema, for annotations only
    from powersteer.config import Config
from powersteer.core.types import ProbeSample, RobotState, WrenchSample
from powersteer.twin.breathing import BreathingMotion, tissue_force, tissue_stiffness
from powersteer.twin.operator import HandIntent, OperatorModel
from powersteer.twin.robot import UrControllerEmulation, pose_from_site, pose_list_from_site
from powersteer.twin.scenarios import SCENARIOS, ScenarioContext, ScenarioRun
from powersteer.twin.sensors import LoadCellModel, LoadCellSample, ProbeSensorModel, WristSensorModel, make_drift
from powersteer.twin.world import World, build_model, home_joint_positions

__all__ = ["RenderUnavailable", "Twin"]


#: MuJoCo's force/torque sensors report the wrench the parent body exerts on the child (a static
#: tool reads +m·g upward; checked in tests/test_twin_sensors.py). Our sensors report the wrench
#: the child (distal) side exerts on the parent: the opposite sign.
_PARENT_ON_CHILD = -1.0


#: the hand's intent before the scenario starts: not touching the tool
_HANDS_OFF = HandIntent(grip=False)

_OBJ_SITE = mujoco.mjtObj.mjOBJ_SITE
#: indices that reorder MuJoCo's object velocity [ω, v] into the UR twist [v, ω]
_ANGULAR_LINEAR = np.array([3, 4, 5, 0, 1, 2])


class RenderUnavailable(RuntimeError):
    """Off-screen rendering could not start (no EGL/OSMesa); the message says what to install."""


def _make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """An off-screen renderer. MUJOCO_GL is read when mujoco is first imported, possibly before this
    package set it to 'egl'; without a display, GLFW cannot work (and may abort the process when
    it fails), so switch the bindings' context class to EGL before creating the renderer."""
    try:
        from mujoco.rendering.classic import gl_context

        cls = getattr(gl_context, "GLContext", None)
        module = getattr(cls, "__module__", "")
        if not os.environ.get("DISPLAY") and not module.startswith(("mujoco.egl", "mujoco.osmesa")):
            from mujoco.egl import GLContext as EglContext

            gl_context.GLContext = EglContext
        return mujoco.Renderer(model, height, width)
    except Exception as exc:  # noqa: BLE001 - any backend failure is reported the same way
        raise RenderUnavailable(
            f"off-screen rendering unavailable (MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}): {exc}. "
            "Set MUJOCO_GL=egl before Python starts and install an EGL driver (e.g. libegl1), "
            "or use MUJOCO_GL=osmesa with OSMesa installed."
        ) from None


class Twin:
    """See the module docstring."""

    def __init__(self, cfg: Config, scenario: str = "static", seed: int = 0, phantom: bool | None = None):
        if not all(hasattr(cfg, k) for k in ("twin", "control", "robot", "frames")):  # the root schema's sections
            raise ValueError(
                f"Twin needs a powersteer.config.Config, got {type(cfg).__name__}; use load_config()"
            )
        if scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r}; choose one of {', '.join(SCENARIOS)}")
        if not isinstance(seed, int | np.integer) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self.cfg = cfg
        tw = cfg.twin
        self.world: World = build_model(cfg)
        w = self.world
        self.model = m = w.model
        self.data = d = mujoco.MjData(m)
        if not np.array_equal(w.arm_dof, np.arange(6)) or not np.array_equal(w.arm_qpos, np.arange(6)):
            raise RuntimeError("the arm joints must be the first six dofs of the MJCF")

        q_home = home_joint_positions(w, cfg)
        self.q_home = q_home.copy()
        d.qpos[:6] = q_home
        d.act[:6] = q_home
        self.robot = UrControllerEmulation(w, cfg, q_home)
        ts = float(m.opt.timestep)
        self._ts = ts
        ratio = self.robot.period_s / ts
        self._ratio = int(round(ratio))
        if abs(ratio - self._ratio) > 1e-6 or self._ratio < 1:
            raise ValueError(
                f"the robot controller period {self.robot.period_s * 1e3:.3f} ms must be a whole number of "
                f"physics steps (twin.physics.timestep_s = {ts * 1e3:.3f} ms)"
            )
        self._kv = np.asarray(tw.robot.servo_kv, dtype=float)
        self._ki = np.asarray(tw.robot.servo_kp, dtype=float) * tw.robot.servo_ki_per_s
        self._i_lim = tw.robot.servo_integral_limit_rad
        self._ki_on = tw.robot.servo_ki_per_s > 0.0
        self._integ = np.zeros(6)
        self._hand = (0.0,) * 6
        self._hand_step = -1  # physics step at which the hand's wrench was last evaluated
        self._next_sample = 0.0
        self._interpolate = tw.robot.setpoint_interpolation == "linear"
        self._inv_ratio = 1.0 / self._ratio
        self._ramp: tuple[np.ndarray, np.ndarray] | None = None
        self._c_target = np.zeros(6)
        self._q_target = np.zeros(6)

        # phantom: enabled in the config and wanted by the scenario (or by the ``phantom`` argument)
        wanted = SCENARIOS[scenario].phantom if phantom is None else bool(phantom)
        self.phantom_present = bool(tw.phantom.enabled and wanted)
        if not self.phantom_present:
            m.geom_conaffinity[w.geom_phantom] = 0
            m.geom_rgba[w.geom_phantom, 3] = 0.25

        # sensors, each with its own generator spawned from the seed
        ss = np.random.SeedSequence(int(seed))
        g_wrist, g_probe, g_load = (np.random.default_rng(s) for s in ss.spawn(3))
        self.wrist = WristSensorModel(tw.wrist, cfg.sensors.wrist_rate_hz, g_wrist, tw.sensor_buffer_s)
        self.probe = ProbeSensorModel(tw.probe, cfg.sensors.probe_rate_hz, g_probe, tw.sensor_buffer_s)
        self.loadcell = LoadCellModel(tw.loadcell, g_load, tw.sensor_buffer_s)
        self.operator = OperatorModel(tw.operator)
        self._intent = HandIntent()
        self._hand_override: HandIntent | None = None
        self._contact_force_base = np.zeros(3)
        self._f6 = np.zeros(6)
        self._vel6 = np.zeros(6)
        self._quat4 = np.zeros(4)  # scratch for the TCP orientation
        self._steps = 0
        self._t_goal = 0.0
        self._init_breathing(scenario, seed)
        self._init_drift(scenario, seed)
        # probe sensor frame -> load-cell axis (z of the load-cell frame)
        self._lc_row = (w.flange_R_loadcell.T @ w.flange_R_probe)[2].copy()
        self._renderer = None
        self._pose_cache: tuple[int, list[float]] | None = None
        # views of the arm's rows of MjData's fixed buffers (each d.<array>[:6] builds a new view)
        self._act6, self._ctrl6, self._qfrc6 = d.act[:6], d.ctrl[:6], d.qfrc_applied[:6]
        self._handle_xpos, self._handle_xmat = d.site_xpos[w.site_handle], d.site_xmat[w.site_handle]
        self._housing_xipos, self._housing_xfrc = d.xipos[w.housing_body], d.xfrc_applied[w.housing_body]

        mujoco.mj_forward(m, d)
        self.loadcell.set_preload(-float(self._lc_row @ self._true_probe()))
        self._home_handle = d.site_xpos[w.site_handle].copy()
        gap = float(d.site_xpos[w.site_tcp][2] - tw.phantom.surface_z_m)
        self.scenario = ScenarioRun(scenario, tw.scenario, gap)
        #: sim time at which the scenario's hand starts (before it: hands off; see start_scenario)
        self.scenario_start_s = 0.0

    # ------------------------------------------------------------------ properties
    @property
    def time(self) -> float:
        """Simulation time, s."""
        return self._steps * self._ts

    @property
    def duration(self) -> float:
        """Length of the scenario, s."""
        return self.scenario.duration

    @property
    def control_period_s(self) -> float:
        """Cycle of the emulated UR controller, s."""
        return self.robot.period_s

    # ------------------------------------------------------------------ robot commands
    def speedl(self, twist_base: np.ndarray, accel: float) -> bool:
        """URScript speedl: TCP twist (base frame), latched until the next command. False if not running."""
        return self.robot.speedl(twist_base, accel)

    def speed_stop(self, decel: float) -> bool:
        """URScript stopl/speedStop: decelerate the TCP to rest at ``decel``."""
        return self.robot.speed_stop(decel)

    def movel(self, pose6, speed: float, accel: float) -> None:
        """Move the TCP linearly to ``pose6`` (x, y, z, rx, ry, rz); blocks in sim time."""
        self.robot.start_movel(np.asarray(pose6, dtype=float), speed, accel)
        self._run_move("movel")

    def movej(self, q6, speed: float, accel: float) -> None:
        """Move the joints to ``q6`` (rad) on a synchronised trapezoid; blocks in sim time."""
        self.robot.start_movej(np.asarray(q6, dtype=float), speed, accel)
        self._run_move("movej")

    def _run_move(self, name: str) -> None:
        t_end = self.time + self.cfg.twin.robot.move_timeout_s
        while not self.robot.move_done():
            if self.time > t_end:
                self.robot.mode = "idle"
                raise ValueError(f"{name}: target not reached within {self.cfg.twin.robot.move_timeout_s} s "
                                 "of sim time (twin.robot.move_timeout_s)")
            if not self.robot.running:
                raise ValueError(f"{name}: {self.robot.status}")
            self.advance(self.robot.period_s)

    def hold_scenario(self) -> None:
        """Keep the hand off the tool until :meth:`start_scenario` (for a hands-off rebias first)."""
        self.scenario_start_s = math.inf
        self._hand_step = -1

    def start_scenario(self) -> None:
        """Start the scenario's hand now (the seed's start-up rebiases hands off first, then arms)."""
        self.scenario_start_s = self.time
        if self.breathing is not None:
            self.breathing.set_events_origin(self.time)
        self.scenario.restart()  # segments are rebuilt from snapshots taken from now on
        self._hand_step = -1     # the hand of this cycle is the scenario's

    @property
    def scenario_time(self) -> float:
        """Time into the scenario, s (negative or -inf before it starts)."""
        return self.time - self.scenario_start_s

    def unlock_protective_stop(self) -> None:
        """Clear a protective stop (as the pendant / dashboard 'unlock protective stop')."""
        self.robot.unlock_protective_stop()

    def set_hand_intent(self, intent: HandIntent | None) -> None:
        """Replace the scenario's hand by a fixed intent (None: back to the scenario)."""
        if intent is not None and not isinstance(intent, HandIntent):
            raise ValueError(f"set_hand_intent needs a HandIntent or None, got {type(intent).__name__}")
        self._hand_override = intent
        self._hand_step = -1

    def hand_handle_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Position and rotation matrix (base frame) of the handle the hand holds."""
        d, w = self.data, self.world
        return d.site_xpos[w.site_handle].copy(), d.site_xmat[w.site_handle].reshape(3, 3).copy()

    # ------------------------------------------------------------------ time
    def advance(self, dt: float) -> None:
        """Integrate physics for ``dt`` seconds of sim time (whole physics steps; remainders carry over)."""
        dt = float(dt)
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f"advance: dt must be a finite non-negative number of seconds, got {dt}")
        self._t_goal += dt
        n_goal = int(math.floor(self._t_goal / self._ts + 1e-6))
        m, d, ts, ratio, step = self.model, self.data, self._ts, self._ratio, mujoco.mj_step
        k = self._steps
        while k < n_goal:
            phase = k % ratio
            if phase == 0:
                self._robot_tick()
                if self.breathing is not None:
                    self._breath_tick()
                if self._hand_step != k:
                    self._hand_tick()
            if self._ramp is not None:
                # interpolated setpoints: one physics step at a time up to the cycle's end (or the goal), the
                # reference velocity and its feed-forward a 1/ratio step further toward this cycle's values
                # before each, reaching them exactly in the cycle's last step
                dc, dq = self._ramp
                ctrl, qfrc = self._ctrl6, self._qfrc6
                last = k - phase + ratio - 1
                end = min(last + 1, n_goal)
                nxt = self._next_sample
                while k < end:
                    if k == last:
                        ctrl[:] = self._c_target
                        qfrc[:] = self._q_target
                        self._ramp = None
                    else:
                        ctrl += dc
                        qfrc += dq
                    step(m, d, 1)
                    k += 1
                    t = (k - 1) * ts  # the state the sensors measured in this step
                    if t + 1e-9 >= nxt:
                        self._steps = k
                        self._sample_sensors(t)
                        nxt = self._next_sample
                self._steps = k
                continue
            # physics steps k .. end-1 up to the next controller tick (or the goal), in one mj_step call
            # unless a sensor sample falls inside: step j leaves the state the sensors measure at t = j·ts,
            # and the first j with j·ts + 1e-9 >= next sample time ends the batch (exactly as one step at
            # a time would sample)
            end = min(k + ratio - phase, n_goal)
            nxt = self._next_sample
            j = max(k, int((nxt - 1e-9) / ts))
            while j * ts + 1e-9 < nxt:
                j += 1
            while j > k and (j - 1) * ts + 1e-9 >= nxt:
                j -= 1
            due = j < end
            n = j + 1 - k if due else end - k
            step(m, d, n)  # the servo actuators integrate q_ref from ctrl = qd_ref
            k += n
            self._steps = k
            if due:
                self._sample_sensors(j * ts)

    def _sample_sensors(self, t: float) -> None:
        wr, pr, lc = self.wrist, self.probe, self.loadcell
        if wr.clock.due(t):
            wr.sample(t, self._true_wrist())
        p_due, l_due = pr.clock.due(t), lc.clock.due(t)
        if p_due or l_due:
            f = self._true_probe()
            if p_due:
                pr.sample(t, f)
            if l_due:
                lc.sample(t, -float(self._lc_row @ f))
        self._next_sample = min(wr.clock.next_t, pr.clock.next_t, lc.clock.next_t)

    def _robot_tick(self) -> None:
        """The emulated UR controller's cycle: joint reference, velocity reference and feed-forward."""
        d, robot = self.data, self.robot
        act = self._act6
        q_ref = robot.q_ref = act.copy()  # the reference the servo actuators integrated over the last cycle
        robot.tick(self._steps * self._ts)
        if robot.q_ref is not q_ref:
            act[:] = robot.q_ref  # movej sets it; speedl leaves it
        # velocity feed-forward (and the optional slow integral), held over the cycle; gravity of the arm
        # and payload is compensated through the joints by MuJoCo's actuatorgravcomp
        c1 = robot.qd_ref
        if self._ki_on:
            integ = self._integ
            integ += (robot.q_ref - d.qpos[:6]) * robot.period_s
            np.clip(integ, -self._i_lim, self._i_lim, out=integ)
            q1 = self._kv * c1 + self._ki * integ
        else:
            q1 = self._kv * c1
        ctrl, qfrc = self._ctrl6, self._qfrc6
        # (float lists compare element-wise like np.array_equal, at a fraction of its cost)
        if self._interpolate and (c1.tolist() != ctrl.tolist() or q1.tolist() != qfrc.tolist()):
            # the drives ramp from the last cycle's setpoints to these over the cycle's physics steps
            self._c_target[:] = c1
            self._q_target[:] = q1
            self._ramp = ((c1 - ctrl) * self._inv_ratio, (q1 - qfrc) * self._inv_ratio)
        else:
            ctrl[:] = c1
            qfrc[:] = q1
            self._ramp = None

    def _hand_tick(self) -> None:
        """The hand's wrench for the controller cycle starting now (evaluated once per cycle, held over its
        physics steps: the arm is position-servoed, so the hand moves it only through the sensor and the
        controller, which run no faster than this). Also run lazily by :meth:`truth` / :meth:`truth_record`
        at a cycle boundary, so the recorded truth at time t is the hand force acting from t on."""
        t = self.time
        self._hand_step = self._steps
        if self.phantom_present:
            f = self._contact_force_base = self._probe_contact_force()
            fz = float(f[2])
        else:
            self._contact_force_base = np.zeros(3)
            fz = 0.0
        if self._hand_override is not None:
            self._intent = self._hand_override
        else:
            ts = t - self.scenario_start_s
            self._intent = self.scenario.intent(ts, self._context) if ts >= 0.0 else _HANDS_OFF
        self.operator.set_intent(self._intent, fz)
        if self.operator.grip:
            self._apply_hand()
        else:
            self._housing_xfrc[:] = 0.0
            self._hand = (0.0,) * 6

    def _hand_now(self) -> None:
        """Evaluate the coming cycle's hand wrench now if the twin stands at a cycle boundary (for the truth)."""
        k = self._steps
        if self._hand_step != k and k % self._ratio == 0:
            self._hand_tick()

    def _apply_hand(self) -> None:
        vel = self._vel6
        mujoco.mj_objectVelocity(self.model, self.data, _OBJ_SITE, self.world.site_handle, vel, 0)
        vl = vel.tolist()
        p = self._handle_xpos.tolist()
        fx, fy, fz, tx, ty, tz = self.operator.wrench(p, vl[3:], self._handle_xmat.tolist(), vl[:3])
        c = self._housing_xipos.tolist()
        rx, ry, rz = p[0] - c[0], p[1] - c[1], p[2] - c[2]
        # force at the housing's centre of mass plus the moment of the handle force about it
        self._housing_xfrc[:] = (fx, fy, fz, tx + ry * fz - rz * fy, ty + rz * fx - rx * fz,
                                 tz + rx * fy - ry * fx)
        self._hand = (fx, fy, fz, tx, ty, tz)

    def _context(self) -> ScenarioContext:
        d, w = self.data, self.world
        return ScenarioContext(
            handle_pos=d.site_xpos[w.site_handle].copy(),
            handle_R=d.site_xmat[w.site_handle].reshape(3, 3).copy(),
            tcp_pos=d.site_xpos[w.site_tcp].copy(),
            surface_z=self.cfg.twin.phantom.surface_z_m,
            home_handle_pos=self._home_handle.copy(),
            params=self.cfg.twin.scenario,
        )

    # ------------------------------------------------------------------ truths
    def _true_wrist(self) -> np.ndarray:
        w = self.world
        out = _PARENT_ON_CHILD * self.data.sensordata[w.sens_wrist]
        if self.wrist.cable.enabled:
            d = self.data
            R = d.site_xmat[w.site_wrist].reshape(3, 3)
            lever = w.flange_R_wrist.T @ np.asarray(self.wrist.cable.lever_m, dtype=float)
            out = out + self.wrist.cable_wrench(R, lever, float(d.qpos[5] - self.q_home[5]))
        return out

    def _true_probe(self) -> np.ndarray:
        return _PARENT_ON_CHILD * self.data.sensordata[self.world.sens_probe][:3]

    def _probe_contact_force(self) -> np.ndarray:
        """Force the phantom exerts on the probe, base frame (sum over contacts)."""
        d, w = self.data, self.world
        total = np.zeros(3)
        gp, gph = w.geom_probe, w.geom_phantom
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = c.geom1, c.geom2
            if (g1 == gp and g2 == gph) or (g1 == gph and g2 == gp):
                mujoco.mj_contactForce(self.model, d, i, self._f6)
                f = c.frame.reshape(3, 3).T @ self._f6[:3]  # on geom2, from geom1 (normal: 1 -> 2)
                total += f if g2 == gp else -f
        return total

    # ------------------------------------------------------------------ readings
    def robot_state(self) -> RobotState:
        """TCP pose (x, y, z, rotation vector) and TCP twist [v, ω] in the base frame; running flag; the six UR
        joints' positions (rad) and velocities (rad/s), MuJoCo's qpos and qvel of the arm (copies)."""
        m, d, w = self.model, self.data, self.world
        s = w.site_tcp
        pose = pose_list_from_site(d.site_xpos[s], d.site_xmat[s], self._quat4)
        self._pose_cache = (self._steps, pose)  # truth_record() of the same step reuses it
        vel = self._vel6
        mujoco.mj_objectVelocity(m, d, _OBJ_SITE, s, vel, 0)
        twist = vel.take(_ANGULAR_LINEAR)  # MuJoCo's [ω, v] as [v, ω]
        robot = self.robot
        return RobotState(t=self._steps * self._ts, tcp_pose=np.array(pose), tcp_twist=twist,
                          running=robot.running, status=robot.status,
                          joint_positions=d.qpos[:6].copy(), joint_velocities=d.qvel[:6].copy())

    def poll_wrist(self) -> list[WrenchSample]:
        """Wrist samples that arrived (after latency) since the last poll; t = arrival time."""
        return self.wrist.poll(self.time)

    def poll_probe(self) -> list[ProbeSample]:
        return self.probe.poll(self.time)

    def poll_loadcell(self) -> list[LoadCellSample]:
        return self.loadcell.poll(self.time)

    def zero_wrist_sensor(self) -> None:
        """The Robotiq 'SET ZRO': the newest raw reading becomes the software offset."""
        self.wrist.zero()

    def zero_probe_sensor(self) -> None:
        """The FSE103 'z' command: the newest raw reading becomes the offset."""
        self.probe.zero()

    def set_noise(self, enabled: bool) -> None:
        """Switch the white noise of every sensor on or off (for tests of the noise-free path)."""
        for s in (self.wrist, self.probe, self.loadcell):
            s.noise_enabled = bool(enabled)

    def joint_positions(self) -> np.ndarray:
        return self.data.qpos[:6].copy()

    def joint_velocities(self) -> np.ndarray:
        return self.data.qvel[:6].copy()

    def truth(self) -> dict:
        """Noise-free quantities (for metrics): hand wrench, contact force, poses, phantom state."""
        self._hand_now()
        d, w = self.data, self.world
        R_w = d.site_xmat[w.site_wrist].reshape(3, 3).copy()
        p_w = d.site_xpos[w.site_wrist].copy()
        p_h = d.site_xpos[w.site_handle].copy()
        grip = self.operator.grip
        fx, fy, fz, tx, ty, tz = self._hand if grip else (0.0,) * 6
        rx, ry, rz = (p_h - p_w).tolist()
        # torque about the wrist-sensor origin: tau_handle + (p_handle - p_wrist) x F
        hand_base = np.array((fx, fy, fz,
                              tx + ry * fz - rz * fy, ty + rz * fx - rx * fz, tz + rx * fy - ry * fx))
        hand_sensor = np.empty(6)
        hand_sensor[:3] = hand_base[:3] @ R_w  # = R_wᵀ F
        hand_sensor[3:] = hand_base[3:] @ R_w
        F = hand_base[:3].copy()
        tau_h = np.array((tx, ty, tz))
        top = float(d.xpos[w.phantom_body][2] + w.phantom_top_offset_m)
        rest = self.cfg.twin.phantom.surface_z_m
        tip_z = float(d.site_xpos[w.site_tcp][2])
        return {
            "t": self.time,
            "hand_wrench_base": hand_base,             # force; torque about the wrist-sensor origin
            "hand_wrench_sensor": hand_sensor,         # the same in the wrist-sensor frame
            "hand_force_handle_base": F,
            "hand_torque_handle_base": tau_h,
            "grip": grip,
            "hand_target_pos": None if self._intent.target_pos is None else self._intent.target_pos.copy(),
            "hand_target_vel": self._intent.target_vel.copy(),
            "probe_contact_force_base": self._probe_contact_force(),
            "wrist_wrench_sensor": self._true_wrist().copy(),      # noise-free, bias-free, un-zeroed
            "probe_force_sensor": self._true_probe().copy(),
            "tcp_pose": pose_from_site(d.site_xpos[w.site_tcp], d.site_xmat[w.site_tcp]),
            "base_R_wrist": R_w,
            "base_R_probe": d.site_xmat[w.site_probe].reshape(3, 3).copy(),
            "wrist_pos_base": p_w,
            "handle_pos_base": p_h,
            "phantom_present": self.phantom_present,
            "phantom_rest_z": rest,
            "phantom_surface_z": top,
            "phantom_deflection_m": rest - top,
            "penetration_m": max(rest - tip_z, 0.0) if self.phantom_present else 0.0,
            "q": d.qpos[:6].copy(),
            "q_ref": self.robot.q_ref.copy(),
            "manipulability": self.robot.manipulability,
            "segment": self.scenario.segment_name if self.scenario_time >= 0.0 else "held",
            "scenario_time": self.scenario_time,
            **self._breath_truth(),
            **self._drift_truth(),
        }

    def truth_record(self) -> dict:
        """The subset of :meth:`truth` the control loop records every cycle, as plain floats and lists
        (the same values, computed without the rest): ``hand_wrench_base``, ``probe_force_base`` (the
        patient's force on the probe), ``tcp_pose``, ``hand_force_handle_base``, ``grip``,
        ``penetration_m``, ``phantom_surface_z``, ``segment``."""
        self._hand_now()
        d, w = self.data, self.world
        grip = self.operator.grip
        if grip:
            fx, fy, fz, tx, ty, tz = self._hand
            hx, hy, hz = d.site_xpos[w.site_handle].tolist()
            wx, wy, wz = d.site_xpos[w.site_wrist].tolist()
            rx, ry, rz = hx - wx, hy - wy, hz - wz
            # torque about the wrist-sensor origin: tau_handle + (p_handle - p_wrist) x F
            hand = [fx, fy, fz, tx + ry * fz - rz * fy, ty + rz * fx - rx * fz, tz + rx * fy - ry * fx]
            force = [fx, fy, fz]
        else:
            hand, force = [0.0] * 6, [0.0] * 3
        cached = self._pose_cache
        if cached is not None and cached[0] == self._steps:
            pose = list(cached[1])
        else:
            pose = pose_list_from_site(d.site_xpos[w.site_tcp], d.site_xmat[w.site_tcp], self._quat4)
        rest = self.cfg.twin.phantom.surface_z_m
        return {
            "hand_wrench_base": hand,
            "probe_force_base": self._probe_contact_force().tolist(),
            "tcp_pose": pose,
            "hand_force_handle_base": force,
            "grip": bool(grip),
            "penetration_m": max(rest - pose[2], 0.0) if self.phantom_present else 0.0,
            "phantom_surface_z": float(d.xpos[w.phantom_body][2] + w.phantom_top_offset_m),
            "segment": self.scenario.segment_name if self.scenario_time >= 0.0 else "held",
            **self._breath_truth(),
            **self._drift_truth(),
        }

    # ------------------------------------------------------------------ sensor drift (issue 19)
    def _init_drift(self, scenario: str, seed: int) -> None:
        """The wrist and probe sensors' zero drift (``twin.wrist.drift``, ``twin.probe.drift``; "scenario": only in
        a scenario that asks for it), each from its own generator spawned from the seed (the noise streams and the
        breathing's are unchanged)."""
        tw = self.cfg.twin
        wanted = getattr(SCENARIOS[scenario], "drift", False)
        g = np.random.SeedSequence(int(seed)).spawn(6)
        self.wrist.drift = make_drift(tw.wrist.drift, wanted, np.random.default_rng(g[4]))
        self.probe.drift = make_drift(tw.probe.drift, wanted, np.random.default_rng(g[5]))
        self.drifting = self.wrist.drift is not None or self.probe.drift is not None

    def sensor_zero_errors(self) -> tuple[np.ndarray, np.ndarray]:
        """The truth of the sensors' bias: what the wrist (6, sensor frame) and the probe (3) read with no true
        load, noise aside (configured bias + drift - the sensor's own zero)."""
        return self.wrist.zero_error(), self.probe.zero_error()

    def _drift_truth(self) -> dict:
        """The drift truth for ``/truth`` (only when a sensor drifts): the sensors' zero errors."""
        if not self.drifting:
            return {}
        w, p = self.sensor_zero_errors()
        return {"wrist_zero_error_sensor": w.tolist(), "probe_zero_error_sensor": p.tolist()}

    # ------------------------------------------------------------------ the breathing patient (issue 13)
    def _init_breathing(self, scenario: str, seed: int) -> None:
        """The breathing motion when the phantom breathes (``twin.phantom.breathing.enabled`` or a breathing
        scenario); its own generator from the seed (the sensors' streams are unchanged)."""
        ph = self.cfg.twin.phantom
        bp = ph.breathing
        m, w = self.model, self.world
        self._phantom_jnt = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "phantom_slide")
        self.surface_normal_base = tuple(w.phantom_normal_base)
        wanted = bp.enabled or getattr(SCENARIOS[scenario], "breathing", False)
        self.breathing: BreathingMotion | None = None
        if not (self.phantom_present and wanted):
            return
        rng = np.random.default_rng(np.random.SeedSequence(int(seed)).spawn(4)[3])
        self.breathing = BreathingMotion(bp, rng)
        # the slide may rise as far as the largest breath plus the events
        reach = bp.amplitude_m * 1.6 * bp.deep_breath_factor + abs(bp.cough_amplitude_m) + abs(bp.shift_m)
        m.jnt_range[self._phantom_jnt, 1] = float(m.jnt_range[self._phantom_jnt, 1]) + reach
        self._breath_damping = ph.damping_ns_per_m
        self._breath_state = self.breathing.state(0.0)
        self._breath_tick()

    def _breath_tick(self) -> None:
        """Once per controller cycle: the rest position moves to the waveform's; the slide spring is the tissue
        law re-linearised about the present compression (tangent stiffness, reference position); the damping
        acts relative to the moving body (a force c·v of the rest position's velocity)."""
        bp = self.cfg.twin.phantom.breathing
        m, d, w = self.model, self.data, self.world
        h, v, _, _ = self._breath_state = self.breathing.state(self._steps * self._ts)
        j = self._phantom_jnt
        if bp.tissue == "exponential":
            comp = h - float(d.qpos[w.phantom_qpos])
            k = tissue_stiffness(bp, comp)
            m.jnt_stiffness[j] = k
            m.qpos_spring[w.phantom_qpos] = h - comp + tissue_force(bp, comp) / k
        else:
            m.qpos_spring[w.phantom_qpos] = h
        d.qfrc_applied[w.phantom_dof] = self._breath_damping * v

    def _breath_truth(self) -> dict:
        """The breathing truth for ``/truth`` (only when the phantom breathes): the rest surface's displacement
        along the normal toward the probe (m) and its velocity, the breathing phase (0 = end-exhale), the true
        end-exhale window, and the surface normal at the contact (the contact frame's; the nominal one off
        contact)."""
        if self.breathing is None:
            return {}
        h, v, ph, gate = self.breathing.state(self.time)
        return {"breath_surface_m": h, "breath_velocity_mps": v, "breath_phase": ph, "breath_gate": bool(gate),
                "surface_normal_base": self._contact_normal()}

    def _contact_normal(self) -> list[float]:
        d, w = self.data, self.world
        gp, gph = w.geom_probe, w.geom_phantom
        for i in range(d.ncon):
            c = d.contact[i]
            if (c.geom1 == gp and c.geom2 == gph) or (c.geom1 == gph and c.geom2 == gp):
                nrm = c.frame[:3]          # from geom1 to geom2
                sign = 1.0 if c.geom1 == gph else -1.0
                return [sign * float(nrm[0]), sign * float(nrm[1]), sign * float(nrm[2])]
        return list(self.surface_normal_base)

    # ------------------------------------------------------------------ rendering
    def render_snapshot(self, path) -> None:
        """Write a PNG of the scene from the 'overview' camera (off-screen, MUJOCO_GL=egl)."""
        rc = self.cfg.twin.render
        if self._renderer is None:
            self._renderer = _make_renderer(self.model, rc.height_px, rc.width_px)
        if self._steps == 0:
            mujoco.mj_forward(self.model, self.data)
        self._renderer.update_scene(self.data, camera="overview")
        img = self._renderer.render()
        from matplotlib.image import imsave

        imsave(str(path), img)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
