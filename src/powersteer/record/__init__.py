"""MCAP logs: write every loop cycle, read it back as numpy columns, even from a killed run.

A log is an MCAP file (https://mcap.dev) whose messages are JSON objects on channels with a JSON
schema (``message_encoding = "json"``, ``schema encoding = "jsonschema"``), so Foxglove and
PlotJuggler open it as is. Every message carries its own time ``t`` (seconds, float, the loop's
clock) next to its fields; the MCAP log time is the same instant in integer nanoseconds.

Topics written by the control loop (field: type, frame)
-------------------------------------------------------
``/wrist/raw``        one wrist F/T sample as it arrived
    ``wrench_sensor``: float[6] [Fx, Fy, Fz, Tx, Ty, Tz] in the sensor frame (N, N·m), not biased
    ``seq``: int, the reader's sequence number
``/probe/raw``        one probe-sensor sample as it arrived
    ``force_sensor``: float[3] in the probe sensor's frame (N); ``seq``: int
``/robot/state``      the robot state used this cycle
    ``tcp_pose``: float[6] (x, y, z, rx, ry, rz) base frame, m and rotation vector (rad)
    ``tcp_twist``: float[6] measured TCP velocity, base frame (m/s, rad/s)
    ``running``: bool
    ``joint_positions``, ``joint_velocities``: float[6] (rad, rad/s; shoulder_pan ... wrist_3), when the robot
    source reports its joints (the twin, a UR over RTDE)
``/control/command``  the controller's output this cycle
    ``twist``: float[6] commanded TCP velocity, base frame
    ``hand_wrench_base``: float[6] filtered, gravity- and contact-compensated hand wrench
    ``probe_force_base``: float[3] filtered probe force
    ``fixture_active``: bool; ``reasons``: list of str (:class:`powersteer.core.types.Reason` values)
    ``wrist_seq``, ``probe_seq``: int, the ``seq`` of the newest wrist / probe sample this cycle gave the
    controller (-1: none yet), so that a reading can be traced to the first command that saw it
``/truth``            the digital twin's ground truth (twin runs only)
    ``hand_wrench_base``: float[6], ``probe_force_base``: float[3], ``tcp_pose``: float[6], and any
    extra float / float-vector fields the twin adds
``/events``           ``text``: str, a human-readable event (arming, faults, scenario phases)

The helpers :meth:`Recorder.wrist_raw`, :meth:`Recorder.probe_raw`, :meth:`Recorder.robot_state`,
:meth:`Recorder.command`, :meth:`Recorder.truth` and :meth:`Recorder.event` write exactly these.

Crash safety: chunks are small (``record.chunk_size_bytes``) and the open chunk is flushed to the
file at least every ``record.flush_interval_s`` of log time, so a run killed with SIGKILL keeps
everything up to the last flush. :func:`read_log` reads linearly (no footer, summary or index
needed) and stops cleanly at the first incomplete record. Non-finite floats are written as JSON
``null`` (strict JSON for other tools) and read back as NaN.

Cost (the loop writes ~3.5 messages per 2 ms cycle): messages are encoded by pydantic-core's JSON
serializer (shortest round-trip floats, UTF-8) and appended to the open chunk directly (same bytes as
``mcap.Writer.add_message``); :func:`read_log` parses the records itself and decodes each topic's
JSON in one call.

The package: :mod:`~powersteer.record.layout` (the topics, the metadata record's name, the Message record's
head), :mod:`~powersteer.record.codec` (the JSON and ROS 2 CDR encodings, :func:`topic_codec`),
:mod:`~powersteer.record.writer` (:class:`Recorder`), :mod:`~powersteer.record.reader` (:func:`read_log`).
"""

from __future__ import annotations

from powersteer.record.codec import TopicCodec, topic_codec
from powersteer.record.layout import (
    LOOP_TOPICS,
    TOPIC_COMMAND,
    TOPIC_EVENTS,
    TOPIC_HOLD,
    TOPIC_PROBE_RAW,
    TOPIC_ROBOT_STATE,
    TOPIC_TRUTH,
    TOPIC_WRIST_COMPENSATED,
    TOPIC_WRIST_RAW,
)
from powersteer.record.reader import Log, Table, iter_messages, read_log, read_metadata
from powersteer.record.writer import Recorder

__all__ = [
    "TOPIC_WRIST_RAW",
    "TOPIC_PROBE_RAW",
    "TOPIC_ROBOT_STATE",
    "TOPIC_COMMAND",
    "TOPIC_TRUTH",
    "TOPIC_EVENTS",
    "TOPIC_HOLD",
    "TOPIC_WRIST_COMPENSATED",
    "LOOP_TOPICS",
    "Recorder",
    "Table",
    "Log",
    "read_log",
    "read_metadata",
    "iter_messages",
    "topic_codec",
    "TopicCodec",
]
