"""The log's names and record layout: its topics, its metadata record's name and profile, and the MCAP Message
record's head (see :mod:`powersteer.record`)."""

from __future__ import annotations

import struct

TOPIC_WRIST_RAW = "/wrist/raw"
TOPIC_PROBE_RAW = "/probe/raw"
TOPIC_ROBOT_STATE = "/robot/state"
TOPIC_COMMAND = "/control/command"
TOPIC_TRUTH = "/truth"
TOPIC_EVENTS = "/events"
#: the contact-force hold's state per cycle (fixture.hold.mode = "force", issue 13): target, normal, phase, gate
TOPIC_HOLD = "/control/hold"
#: the gravity-compensated, unfiltered hand wrench at each new wrist sample (base frame, sensor origin)
TOPIC_WRIST_COMPENSATED = "/wrist/compensated"
LOOP_TOPICS = (TOPIC_WRIST_RAW, TOPIC_PROBE_RAW, TOPIC_ROBOT_STATE, TOPIC_COMMAND, TOPIC_TRUTH, TOPIC_EVENTS)

_PROFILE = "powersteer"
_METADATA_NAME = "powersteer"

#: a Message record: opcode 0x05, record length (u64), channel id (u16), sequence (u32), log time and
#: publish time (u64 ns), then the data (MCAP spec, https://mcap.dev/spec#message-op0x05)
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_OP = 0x05
_MESSAGE_FIXED = 22  # bytes of a Message record's fields before its data
