"""The ``ros`` section of the configuration: the ROS 2 bridge's rates, queues, the external goal's time-out and the
pose target's law."""

from __future__ import annotations

from powersteer.core.schema import F, Section

__all__ = ["RosParams"]


class RosParams(Section):
    publish_rate_hz: float = F(
        100.0,
        "state topics (wrenches, twist, poses) at 100 Hz: ros2_control's controller_manager update_rate in its "
        "examples, the rate its force_torque_sensor_broadcaster publishes at; a divisor of control.rate_hz "
        "(every n-th cycle is published, so the rate is exact on the loop's clock)",
        gt=0.0, le=1000.0,
    )
    diagnostics_rate_hz: float = F(
        1.0, "diagnostic_updater's default period, 1 s (ROS 2 diagnostics); also published at once on a change of "
        "state (armed, rebiasing, latched, faults)", gt=0.0, le=100.0,
    )
    qos_depth: int = F(
        10, "rclpy's usual history depth (KEEP_LAST 10, the rclpy tutorials' publishers); the bridge's own "
        "tap keeps ros.tap_snapshots", ge=1, le=10000,
    )
    tap_snapshots: int = F(
        1000, "the bridge's drop-oldest buffer of the loop's cycles: 2 s at 500 Hz (session.channels.Tap's "
        "default)", ge=1, le=1_000_000,
    )
    poll_period_s: float = F(
        0.002, "the bridge thread drains the loop's buffer this often: one control period at 500 Hz, so a "
        "published cycle waits at most one period in the buffer", gt=0.0, le=0.1,
    )
    goal_timeout_s: float = F(
        0.1,
        "an external goal older than this is stale and its assist leaves the command at the next cycle: 5 "
        "messages of a 50 Hz goal stream missed; chosen far below diff_drive_controller's cmd_vel_timeout "
        "(0.5 s, ros2_controllers) because the probe touches a patient",
        gt=0.0, le=5.0,
    )
    dds_priority: int = F(
        10, "SCHED_FIFO priority of the ROS 2 node's own threads (DDS discovery and transport, which deliver the "
        "goals and the service calls) in a run at real-time priority: above normal load, so a goal arrives on a "
        "busy PC; below the loop (run.realtime_priority 80), ur_rtde's threads and the emulated devices (70), so "
        "they never compete with those (ur_rtde's real-time example leaves its other threads at normal priority; "
        "10 assumed). Capped at run.realtime_priority - 1; with run.realtime_priority = 0, or 0 here: normal "
        "scheduling", ge=0, le=98,
    )
    service_timeout_s: float = F(
        1.0, "a stop/arm service waits this long for the loop's answer (the loop answers within one cycle; a "
        "loop that does not run answers nothing)", gt=0.0, le=60.0,
    )
    # the pose target (goal/pose): a proportional law toward it, then the same gate and caps as a twist goal
    pose_goal_gain_per_s: float = F(
        1.5, "v = gain x position error: moveit_servo's pose tracking default (x/y/z_proportional_gain 1.5 in its "
        "config/pose_tracking_settings.yaml), a 0.67 s time constant", gt=0.0, le=50.0,
    )
    pose_goal_max_speed_mps: float = F(
        0.05, "the pose target's approach speed bound: a fifth of the hand's cap safety.max_linear_speed_mps "
        "(ISO 10218's reduced speed 250 mm/s), slow enough to follow and stop by hand near a patient (assumed); "
        "the law saturates beyond 3.3 cm of error at the default gain. The safety caps apply on top",
        gt=0.0, le=1.0,
    )
    pose_goal_angular_gain_per_s: float = F(
        0.5, "ω = gain x rotation error (rotation vector): moveit_servo's pose tracking default "
        "(angular_proportional_gain 0.5)", gt=0.0, le=50.0,
    )
    pose_goal_max_angular_speed_rps: float = F(
        0.2, "the pose target's rotation speed bound: a fifth of safety.max_angular_speed_rps, as the linear "
        "bound is of the linear cap (assumed); the safety caps apply on top", gt=0.0, le=3.2,
    )
