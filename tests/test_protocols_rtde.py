"""RTDE codec: byte-exact packages from the protocol notes, field tables, recipes, stream decoder."""

import math
import struct

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from fuzz_helpers import feed_all, fuzz_settings
from powersteer.protocols import rtde
from powersteer.protocols.rtde import PackageType as T

FUZZ = fuzz_settings()


# ----------------------------------------------------------------------------- byte-exact examples
def test_client_input_package_matches_verified_bytes():
    # protocols.md 1.2 [VERIFIED]: recipe 1, input_double_register_24=0.5, input_int_register_24=7
    recipe = rtde.Recipe.from_names(
        1, ["input_double_register_24", "input_int_register_24"], rtde.INPUT_FIELDS
    )
    pkt = recipe.encode({"input_double_register_24": 0.5, "input_int_register_24": 7})
    payload = bytes.fromhex("01 3fe0000000000000 00000007")
    assert pkt == struct.pack(">HB", 3 + len(payload), 85) + payload
    assert pkt[:3] == bytes.fromhex("0010 55")
    assert recipe.decode(pkt[3:]) == {"input_double_register_24": 0.5, "input_int_register_24": 7}


def test_request_protocol_version_is_00_02():
    # ur_rtde sends the payload bytes 00 02; size 5 = header 3 + 2
    assert rtde.encode_request_protocol_version() == bytes.fromhex("0005 56 0002")
    assert rtde.decode_request_protocol_version(bytes.fromhex("0002")) == 2
    assert rtde.encode_accepted(T.REQUEST_PROTOCOL_VERSION, True) == bytes.fromhex("0004 56 01")
    assert rtde.encode_accepted(T.CONTROL_PACKAGE_START, False) == bytes.fromhex("0004 53 00")


def test_package_type_values_are_the_ascii_letters():
    assert {t.name: chr(t.value) for t in T} == {
        "REQUEST_PROTOCOL_VERSION": "V",
        "GET_URCONTROL_VERSION": "v",
        "TEXT_MESSAGE": "M",
        "DATA_PACKAGE": "U",
        "CONTROL_PACKAGE_SETUP_OUTPUTS": "O",
        "CONTROL_PACKAGE_SETUP_INPUTS": "I",
        "CONTROL_PACKAGE_START": "S",
        "CONTROL_PACKAGE_PAUSE": "P",
    }


def test_type_sizes_follow_the_guide_table():
    assert rtde.TYPE_SIZES == {
        "BOOL": 1,
        "UINT8": 1,
        "UINT32": 4,
        "UINT64": 8,
        "INT32": 4,
        "DOUBLE": 8,
        "VECTOR3D": 24,
        "VECTOR6D": 48,
        "VECTOR6INT32": 24,
        "VECTOR6UINT32": 24,
    }


def test_setup_outputs_request_bytes_and_trailing_comma():
    names = ["timestamp", "actual_q"]
    pkt = rtde.encode_setup_outputs(names, 125.0)
    body = struct.pack(">d", 125.0) + b"timestamp,actual_q"
    assert pkt == struct.pack(">HB", 3 + len(body), ord("O")) + body
    # ur_rtde appends a trailing comma; the decoder ignores the empty last item
    pkt2 = rtde.encode_setup_outputs(names, 500.0, trailing_comma=True)
    assert pkt2.endswith(b"actual_q,")
    assert rtde.decode_setup_outputs(pkt2[3:]) == (500.0, names)
    assert rtde.decode_setup_inputs(rtde.encode_setup_inputs(names, trailing_comma=True)[3:]) == names


def test_not_found_reply_matches_urcl_test_bytes():
    # URCL test parse_not_accepted_setup_output_protocolv2: payload 00 'NOT_FOUND,VECTOR6D'
    rid, types = rtde.answer_setup(["no_such_field", "actual_q"], rtde.OUTPUT_FIELDS, recipe_id=1)
    assert (rid, types) == (0, ["NOT_FOUND", "VECTOR6D"])
    pkt = rtde.encode_setup_reply(T.CONTROL_PACKAGE_SETUP_OUTPUTS, rid, types)
    assert pkt[3:] == b"\x00NOT_FOUND,VECTOR6D"
    assert rtde.decode_setup_reply(pkt[3:]) == (0, ["NOT_FOUND", "VECTOR6D"])
    # IN_USE, as URCL parse_not_accepted_setup_inputs: 00 'IN_USE,IN_USE'
    rid, types = rtde.answer_setup(
        ["input_int_register_0", "input_double_register_0"],
        rtde.INPUT_FIELDS,
        3,
        in_use={"input_int_register_0", "input_double_register_0"},
    )
    assert rtde.encode_setup_reply(T.CONTROL_PACKAGE_SETUP_INPUTS, rid, types)[3:] == b"\x00IN_USE,IN_USE"
    with pytest.raises(ValueError, match="NOT_FOUND"):
        rtde.Recipe.from_names(1, ["no_such_field"], rtde.OUTPUT_FIELDS)


def test_accepted_setup_keeps_the_recipe_id():
    assert rtde.answer_setup(["timestamp", "robot_mode"], rtde.OUTPUT_FIELDS, 1) == (1, ["DOUBLE", "INT32"])


# ----------------------------------------------------------------------------- field tables
# protocols.md 1.7 [VERIFIED]: the 58 names ur_rtde 1.6.5's receive interface requested from a 5.11 controller
UR_RTDE_RECEIVE_DEFAULT = (
    (
        "timestamp target_q target_qd target_qdd target_current target_moment actual_q actual_qd "
        "actual_current joint_control_output actual_TCP_pose actual_TCP_speed actual_TCP_force "
        "target_TCP_pose target_TCP_speed actual_digital_input_bits joint_temperatures "
        "actual_execution_time robot_mode joint_mode safety_mode actual_tool_accelerometer speed_scaling "
        "target_speed_fraction actual_momentum actual_main_voltage actual_robot_voltage "
        "actual_robot_current actual_joint_voltage actual_digital_output_bits runtime_state "
        "standard_analog_input0 standard_analog_input1 standard_analog_output0 standard_analog_output1 "
        "robot_status_bits safety_status_bits ft_raw_wrench payload payload_cog payload_inertia "
        "output_int_register_2"
    ).split()
    + [f"output_int_register_{i}" for i in range(12, 20)]
    + [f"output_double_register_{i}" for i in range(12, 20)]
)
# protocols.md 1.8 [VERIFIED]: the control interface's output recipe
UR_RTDE_CONTROL_OUTPUTS = (
    ["timestamp", "robot_status_bits", "safety_status_bits", "runtime_state"]
    + [f"output_int_register_{i}" for i in range(3)]
    + [f"output_double_register_{i}" for i in range(6)]
)


def test_every_name_ur_rtde_requests_is_known():
    assert len(UR_RTDE_RECEIVE_DEFAULT) == 58
    missing = [n for n in UR_RTDE_RECEIVE_DEFAULT + UR_RTDE_CONTROL_OUTPUTS if n not in rtde.OUTPUT_FIELDS]
    assert missing == []
    # the control/io interfaces write these (lower range and, with upper-range registers, offset 24)
    inputs = [f"input_int_register_{i}" for i in range(48)] + [
        f"input_double_register_{i}" for i in range(48)
    ]
    inputs += [
        "standard_digital_output_mask",
        "standard_digital_output",
        "configurable_digital_output_mask",
        "configurable_digital_output",
        "tool_digital_output_mask",
        "tool_digital_output",
        "speed_slider_mask",
        "speed_slider_fraction",
        "standard_analog_output_mask",
        "standard_analog_output_type",
        "standard_analog_output_0",
        "standard_analog_output_1",
        "external_force_torque",
    ]
    assert [n for n in inputs if n not in rtde.INPUT_FIELDS] == []
    assert "output_int_register_48" not in rtde.OUTPUT_FIELDS
    assert "bogus" not in rtde.OUTPUT_FIELDS


def test_field_types_that_ur_rtde_decodes_with_its_own_table():
    f = rtde.OUTPUT_FIELDS
    assert f["robot_mode"] == f["safety_mode"] == "INT32"
    assert f["runtime_state"] == f["robot_status_bits"] == f["safety_status_bits"] == "UINT32"
    assert f["joint_mode"] == "VECTOR6INT32"
    assert f["actual_digital_input_bits"] == f["actual_digital_output_bits"] == "UINT64"
    vec3 = {n for n, t in f.items() if t == "VECTOR3D"}
    assert vec3 == {"actual_tool_accelerometer", "payload_cog", "elbow_position", "elbow_velocity"}
    assert all(t in rtde.TYPE_FORMATS for t in list(f.values()) + list(rtde.INPUT_FIELDS.values()))


# ----------------------------------------------------------------------------- round trips
def value_strategy(typ: str):
    dbl = st.floats(allow_nan=False, allow_infinity=True)
    scalar = {
        "BOOL": st.booleans(),
        "UINT8": st.integers(0, 2**8 - 1),
        "UINT32": st.integers(0, 2**32 - 1),
        "UINT64": st.integers(0, 2**64 - 1),
        "INT32": st.integers(-(2**31), 2**31 - 1),
        "DOUBLE": dbl,
    }
    if typ in scalar:
        return scalar[typ]
    inner = {
        "VECTOR3D": dbl,
        "VECTOR6D": dbl,
        "VECTOR6INT32": scalar["INT32"],
        "VECTOR6UINT32": scalar["UINT32"],
    }
    n = 3 if typ == "VECTOR3D" else 6
    return st.tuples(*[inner[typ]] * n)


@st.composite
def recipe_and_values(draw):
    types = draw(st.lists(st.sampled_from(sorted(rtde.TYPE_FORMATS)), min_size=1, max_size=12))
    names = tuple(f"f{i}" for i in range(len(types)))
    rid = draw(st.integers(1, 255))
    values = {n: draw(value_strategy(t)) for n, t in zip(names, types, strict=True)}
    return rtde.Recipe(rid, names, tuple(types)), values


@FUZZ
@given(recipe_and_values())
def test_data_package_round_trip(rv):
    recipe, values = rv
    pkt = recipe.encode(values)
    assert len(pkt) == 3 + recipe.payload_size
    assert recipe.payload_size == 1 + sum(rtde.TYPE_SIZES[t] for t in recipe.types)
    rid, back = rtde.decode_data_package({recipe.recipe_id: recipe}, pkt[3:])
    assert rid == recipe.recipe_id
    assert back == values  # doubles are carried bit-exactly


@FUZZ
@given(st.text(max_size=80), st.text(max_size=40), st.integers(0, 3))
def test_text_message_round_trip(msg, src, level):
    assume(len(msg.encode()) <= 255 and len(src.encode()) <= 255)
    pkt = rtde.encode_text_message(msg, src, level)
    assert rtde.decode_text_message(pkt[3:]) == (msg, src, level)


def test_version_round_trip_and_errors():
    pkt = rtde.encode_urcontrol_version(5, 11, 1, 108318)
    assert pkt[:3] == bytes.fromhex("0013 76")
    assert rtde.decode_urcontrol_version(pkt[3:]) == (5, 11, 1, 108318)
    with pytest.raises(ValueError, match="16 bytes"):
        rtde.decode_urcontrol_version(b"\x00" * 15)
    with pytest.raises(ValueError, match="needs 6 values"):
        rtde.Recipe(1, ("q",), ("VECTOR6D",)).encode([[1.0, 2.0]])
    with pytest.raises(ValueError, match="does not fit"):
        rtde.Recipe(1, ("i",), ("INT32",)).encode([2**31])
    with pytest.raises(ValueError, match="expected 9 bytes"):
        rtde.Recipe(1, ("d",), ("DOUBLE",)).decode(b"\x01\x00")
    with pytest.raises(ValueError, match="1..255"):
        rtde.Recipe(0, ("d",), ("DOUBLE",))


# ----------------------------------------------------------------------------- stream decoder
def any_packet():
    return st.one_of(
        st.just(rtde.encode_request_protocol_version()),
        st.just(rtde.encode_accepted(T.CONTROL_PACKAGE_START, True)),
        st.just(rtde.encode_get_urcontrol_version()),
        st.builds(rtde.encode_urcontrol_version, *[st.integers(0, 2**32 - 1)] * 4),
        st.builds(
            lambda n, f: rtde.encode_setup_outputs(n, f),
            st.lists(st.sampled_from(UR_RTDE_RECEIVE_DEFAULT), min_size=1, max_size=10),
            st.floats(1, 500),
        ),
        st.builds(rtde.encode_text_message, st.text(max_size=20), st.text(max_size=10), st.integers(0, 3)),
        recipe_and_values().map(lambda rv: rv[0].encode(rv[1])),
    )


@FUZZ
@given(st.lists(any_packet(), max_size=8), st.lists(st.integers(0, 10**6), max_size=12))
def test_packets_split_identically_for_any_chunking(packets, cuts):
    stream = b"".join(packets)
    whole = rtde.PacketDecoder()
    got_whole = whole.feed(stream)
    dec = rtde.PacketDecoder()
    got = feed_all(dec, stream, cuts)
    assert got == got_whole
    assert [rtde.encode_packet(p.type, p.payload) for p in got] == packets
    assert (dec.frames_ok, dec.frames_bad, dec.bytes_discarded, dec.pending) == (len(packets), 0, 0, 0)


@FUZZ
@given(st.binary(max_size=400), st.lists(st.integers(0, 10**6), max_size=8))
def test_arbitrary_bytes_never_raise_and_every_byte_is_accounted(data, cuts):
    dec = rtde.PacketDecoder()
    got = feed_all(dec, data, cuts)
    assert dec.frames_ok == len(got)
    assert sum(3 + len(p.payload) for p in got) + dec.bytes_discarded + dec.pending == len(data)
    ref = rtde.PacketDecoder()
    assert ref.feed(data) == got
    assert (ref.frames_bad, ref.bytes_discarded) == (dec.frames_bad, dec.bytes_discarded)


@FUZZ
@given(
    st.binary(max_size=64).map(lambda b: bytes(x | 0x10 for x in b)),  # every byte >= 0x10
    st.lists(any_packet(), min_size=1, max_size=5),
    st.lists(st.integers(0, 10**6), max_size=8),
)
def test_packets_after_garbage_are_recovered_exactly(garbage, packets, cuts):
    # A header whose size high byte is >= 0x10 claims >= 4096 bytes; with max_size 4095 it cannot be a package
    # so every garbage position is rejected and the counters are exact.
    assume(all(len(p) <= 4095 for p in packets))
    stream = garbage + b"".join(packets)
    dec = rtde.PacketDecoder(max_size=4095)
    got = feed_all(dec, stream, cuts)
    assert [rtde.encode_packet(p.type, p.payload) for p in got] == packets
    assert (dec.frames_bad, dec.bytes_discarded, dec.pending) == (0, len(garbage), 0)


def test_impossible_sizes_count_as_bad_frames():
    good = rtde.encode_urcontrol_version(5, 11, 1, 1)
    bad_start = bytes.fromhex("0008 53 ffffffffff")  # 'S' with a 5-byte payload (legal: 0 or 1)
    dec = rtde.PacketDecoder()
    assert dec.feed(bad_start + good) == [rtde.Packet(118, good[3:])]
    assert (dec.frames_bad, dec.bytes_discarded) == (1, len(bad_start))
    # a data package whose size does not match its registered recipe
    recipe = rtde.Recipe(2, ("timestamp",), ("DOUBLE",))
    dec = rtde.PacketDecoder()
    dec.expect_recipe(recipe)
    wrong = rtde.encode_packet(T.DATA_PACKAGE, b"\x02" + b"\xff" * 7)  # 8-byte payload, recipe needs 9
    right = recipe.encode([math.pi])
    got = dec.feed(wrong + right)
    assert got == [rtde.Packet(85, right[3:])]
    assert dec.frames_bad == 1 and dec.bytes_discarded == len(wrong)
