"""Dashboard server text: request parsing and replies in the forms clients match."""

import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fuzz_helpers import feed_all, fuzz_settings
from powersteer.protocols import dashboard as db
from powersteer.protocols.dashboard import Command as C

FUZZ = fuzz_settings()

# Reply patterns clients match with a full regex match
# (URCL dashboard_client_implementation_g5.cpp, g_command_list)
URCL_PATTERNS = {
    C.PLAY: r"Starting program",
    C.STOP: r"Stopped",
    C.PAUSE: r"Pausing program",
    C.QUIT: r"Disconnected",
    C.SHUTDOWN: r"Shutting down",
    C.UNLOCK_PROTECTIVE_STOP: r"Protective stop releasing",
    C.RUNNING: r"(?:Program running: ).*",
    C.ROBOTMODE: r"(?:Robotmode: ).*",
    C.GET_LOADED_PROGRAM: r"(?:Loaded program: ).*",
    C.POPUP: r"showing popup",
    C.CLOSE_POPUP: r"closing popup",
    C.ADD_TO_LOG: r"Added log message",
    C.IS_PROGRAM_SAVED: r"(?:true|false).*",
    C.PROGRAM_STATE: r"(STOPPED|PLAYING|PAUSED) .*",
    C.POLYSCOPE_VERSION: r"(?:URSoftware ).*",
    C.POWER_ON: r"Powering on",
    C.POWER_OFF: r"Powering off",
    C.BRAKE_RELEASE: r"Brake releasing",
    C.SAFETYMODE: r"(?:Safetymode: ).*",
    C.SAFETYSTATUS: r"(?:Safetystatus: ).*",
    C.CLOSE_SAFETY_POPUP: r"closing safety popup",
    C.RESTART_SAFETY: r"Restarting safety",
    C.IS_IN_REMOTE_CONTROL: r"(?:true|false)",
    C.GET_SERIAL_NUMBER: r"(?:20).*",
    C.GET_ROBOT_MODEL: r"(?:UR).*",
    C.GET_OPERATIONAL_MODE: r"(NONE|MANUAL|AUTOMATIC)",
}


def playing() -> db.RobotStatus:
    return db.RobotStatus(program_state="PLAYING", loaded_program="/programs/scan.urp")


@pytest.mark.parametrize("cmd", sorted(URCL_PATTERNS, key=lambda c: c.value))
def test_replies_match_client_patterns(cmd):
    line = cmd.value + (" hello" if cmd in (C.POPUP, C.ADD_TO_LOG) else "")
    reply = db.format_reply(db.parse_request(line + "\n"), playing())
    assert re.fullmatch(URCL_PATTERNS[cmd], reply), (line, reply)


def test_load_reply_names_the_program():
    req = db.parse_request("load /programs/scan.urp\r\n")
    assert (req.command, req.argument) == (C.LOAD, "/programs/scan.urp")
    assert re.fullmatch(
        r"(?:Loading program: ).*(?:/programs/scan.urp).*", db.format_reply(req, db.RobotStatus())
    )
    st_ = db.RobotStatus(available_programs=frozenset({"/programs/other.urp"}))
    assert db.format_reply(req, st_).startswith("File not found")
    assert db.parse_request("load installation default.installation").command is C.LOAD_INSTALLATION


def test_status_dependent_replies():
    idle = db.RobotStatus(robot_mode="IDLE", safety_mode="PROTECTIVE_STOP", remote_control=False)
    reply = db.format_reply
    assert reply(db.parse_request("robotmode"), idle) == "Robotmode: IDLE"
    assert reply(db.parse_request("safetymode"), idle) == "Safetymode: PROTECTIVE_STOP"
    assert reply(db.parse_request("is in remote control"), idle) == "false"
    assert reply(db.parse_request("running"), idle) == "Program running: false"
    assert reply(db.parse_request("running"), playing()) == "Program running: true"
    assert reply(db.parse_request("programState"), playing()) == "PLAYING scan.urp"
    assert reply(db.parse_request("play"), idle) == "Failed to execute: play"
    assert reply(db.parse_request("get loaded program"), idle) == "No program loaded"
    assert reply(db.parse_request("frobnicate"), idle) == "could not understand: 'frobnicate'"
    with pytest.raises(ValueError, match="program_state"):
        db.RobotStatus(program_state="RUNNING")


def test_parsing_is_case_insensitive_and_exact():
    assert db.parse_request("POWER ON\r\n").command is C.POWER_ON
    assert db.parse_request("polyscopeversion").command is C.POLYSCOPE_VERSION
    assert db.parse_request("power").command is C.UNKNOWN
    assert db.parse_request("stopped").command is C.UNKNOWN
    assert db.parse_request("close safety popup").command is C.CLOSE_SAFETY_POPUP
    assert db.parse_request("close popup").command is C.CLOSE_POPUP
    assert db.parse_request(b"popup Hello there\n") == db.Request(C.POPUP, "Hello there", "popup Hello there")


def test_client_side_parsers():
    status = db.RobotStatus(polyscope_version="5.11.1.108318", polyscope_build="Nov 15 2021")
    v = db.format_reply(db.parse_request("PolyscopeVersion"), status)
    assert v == "URSoftware 5.11.1.108318 (Nov 15 2021)"
    assert re.search(r"\d+.\d+.\d+.\d+", v)  # ur_rtde's regex
    assert db.parse_polyscope_version(v) == (5, 11, 1, 108318)
    assert db.parse_polyscope_version("URSoftware 3.15.7.106331 (Jan 01 2022)")[:2] == (3, 15)
    assert db.parse_robotmode("Robotmode: RUNNING") == "RUNNING"
    assert db.parse_safetystatus("Safetystatus: NORMAL") == "NORMAL"
    assert db.parse_program_state("STOPPED <unnamed>") == ("STOPPED", "<unnamed>")
    assert db.parse_running("Program running: true") is True
    assert db.parse_bool_reply("false scan.urp") is False
    with pytest.raises(ValueError, match="Robotmode"):
        db.parse_robotmode("Safetymode: NORMAL")
    assert db.encode_line(db.BANNER) == b"Connected: Universal Robots Dashboard Server\n"
    assert db.ROBOT_MODE_NAMES[7] == "RUNNING" and db.SAFETY_MODE_NAMES[3] == "PROTECTIVE_STOP"


@FUZZ
@given(st.binary(max_size=300), st.lists(st.integers(0, 10**6), max_size=8))
def test_line_decoder_and_parser_never_raise(data, cuts):
    dec = db.LineDecoder(max_line=40)
    lines = feed_all(dec, data, cuts)
    ref = db.LineDecoder(max_line=40)
    assert ref.feed(data) == lines and ref.frames_bad == dec.frames_bad
    assert len(lines) + dec.frames_bad <= data.count(b"\n") + 1
    for ln in lines:
        req = db.parse_request(ln)
        assert isinstance(db.format_reply(req, db.RobotStatus()), str)


def test_line_decoder_splits_requests():
    dec = db.LineDecoder(max_line=20)
    assert dec.feed(b"power on\r\nbrake rel") == ["power on"]
    assert dec.feed(b"ease\n" + b"x" * 30 + b"\nplay\n") == ["brake release", "play"]
    assert dec.frames_bad == 1 and dec.bytes_discarded == 31
