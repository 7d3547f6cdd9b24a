"""The topic contract: records -> messages -> CDR bytes -> messages -> records, codec validation,
topic names and QoS (jam_interfaces/jam_contract).

In-process only (no ROS processes): needs rclpy and the generated jam_interfaces messages from the
colcon install (`. ./env.sh`).
"""
import dataclasses
import math

import numpy as np
import pytest

pytest.importorskip("rclpy")
jm = pytest.importorskip("jam_interfaces.msg")
if not hasattr(jm, "Bearings"):  # the source tree's msg/ directory, not the generated package
    pytest.skip("generated jam_interfaces messages not found: source env.sh", allow_module_level=True)

from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from jam_contract import codecs, records, topics  # noqa: E402
from jam_contract.codecs import CodecError  # noqa: E402

U32_MAX = 2**32 - 1
# builtin_interfaces/Time: int32 sec, uint32 nanosec
STAMP_MAX_NS = (2**31 - 1) * 1_000_000_000 + 999_999_999
EDGE_STAMPS = [0, 1, 999_999_999, 1_000_000_000, 1_999_999_999, 2_000_000_001, 123_456_789_012, STAMP_MAX_NS]


# -- helpers -------------------------------------------------------------------------------------
def cdr(msg):
    """The message as it arrives after a trip over the wire: serialized and deserialized."""
    data = serialize_message(msg)
    assert isinstance(data, bytes) and len(data) > 0
    return deserialize_message(data, type(msg))


def assert_records_equal(got, want):
    assert type(got) is type(want)
    for f in dataclasses.fields(want):
        a, b = getattr(got, f.name), getattr(want, f.name)
        if isinstance(b, np.ndarray):
            assert isinstance(a, np.ndarray), f.name
            assert a.shape == b.shape, f"{f.name}: shape {a.shape} != {b.shape}"
            assert a.dtype == b.dtype, f"{f.name}: dtype {a.dtype} != {b.dtype}"
            assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), f"{f.name}: {a} != {b}"
        else:
            assert a == b, f"{f.name}: {a!r} != {b!r}"


def assert_stamp(msg, ns: int, frame: str):
    assert msg.header.frame_id == frame
    assert msg.header.stamp.sec == ns // 1_000_000_000
    assert msg.header.stamp.nanosec == ns % 1_000_000_000
    assert 0 <= msg.header.stamp.nanosec < 1_000_000_000


# -- stamps --------------------------------------------------------------------------------------
@pytest.mark.parametrize("ns", EDGE_STAMPS)
def test_stamp_ns_round_trip_with_nanosec_carry(ns):
    stamp = codecs.ns_to_stamp(ns)
    assert 0 <= stamp.nanosec < 1_000_000_000
    assert codecs.stamp_to_ns(stamp) == ns
    assert codecs.stamp_to_ns(cdr(jm.Bearings(header=Header(stamp=stamp))).header.stamp) == ns


def test_stamp_carry_example():
    stamp = codecs.ns_to_stamp(1_999_999_999)
    assert (stamp.sec, stamp.nanosec) == (1, 999_999_999)
    stamp = codecs.ns_to_stamp(2_000_000_000)
    assert (stamp.sec, stamp.nanosec) == (2, 0)


# -- one round trip per record type --------------------------------------------------------------
@pytest.mark.parametrize("jammer", [0, 1, 7])
@pytest.mark.parametrize("ns", [0, 1_999_999_999, STAMP_MAX_NS])
def test_observation_round_trip(jammer, ns):
    obs = records.Observation(3, 399, ns, -0.25, np.array([0.5, -3.0, math.pi]), 0.1)
    m = cdr(codecs.observation_to_msg(obs, jammer))
    assert_stamp(m, ns, f"jammer_{jammer}/body")
    assert (m.episode, m.step) == (3, 399)
    back = codecs.msg_to_observation(m, 3)
    assert_records_equal(back, obs)
    assert back.bearings.dtype == np.float64


def test_beam_command_round_trip():
    c = records.BeamCommand(U32_MAX, 12, 1_999_999_999, -0.0123456789, math.pi / 2)
    m = cdr(codecs.command_to_msg(c, 1))
    assert_stamp(m, 1_999_999_999, "jammer_1/body")
    back = codecs.msg_to_command(m)
    assert_records_equal(back, c)
    assert back.delta == c.delta and back.beam_angle == c.beam_angle  # float64 exact


def test_decision_record_round_trip_float32_exact():
    f32 = np.finfo(np.float32)
    x = np.array([0.1, -math.pi, 2 * math.pi, 1e-3, 0.999, -0.0, f32.max, f32.tiny, f32.smallest_subnormal,
                  1.0 / 3.0], dtype=np.float32)
    d = records.DecisionRecord(5, 17, 1_999_999_999, "jammer_1", x, 0.123456789012345, -1.5e-7, "sha256:abc123")
    m = cdr(codecs.decision_to_msg(d, 1))
    assert_stamp(m, 1_999_999_999, "jammer_1/body")
    back = codecs.msg_to_decision(m, x.size)
    assert_records_equal(back, d)
    assert back.belief_input.dtype == np.float32
    assert back.belief_input.tobytes() == x.tobytes()  # bit for bit, -0.0 and subnormals included


def test_decision_record_float64_input_is_stored_as_float32():
    x64 = np.random.default_rng(0).normal(size=5)
    d = records.DecisionRecord(0, 0, 0, "jammer_0", x64, 0.0, 0.0, "untrained-seed0")
    back = codecs.msg_to_decision(cdr(codecs.decision_to_msg(d, 0)))
    assert back.belief_input.dtype == np.float32
    assert back.belief_input.tobytes() == x64.astype(np.float32).tobytes()


@pytest.mark.parametrize("W,M", [(1, 1), (2, 2), (3, 5)])
def test_jam_status_round_trip(W, M):
    rng = np.random.default_rng(W * 10 + M)
    by = rng.integers(0, W + 1, size=M).astype(np.int64)
    s = records.JamStatus(2, 100, 1_999_999_999, by > 0, by, rng.choice([1.0, 2.0, -float(M)], size=W),
                          rng.uniform(-math.pi / 2, math.pi / 2, size=W))
    m = cdr(codecs.jam_status_to_msg(s))
    assert_stamp(m, 1_999_999_999, "world")
    back = codecs.msg_to_jam_status(m, W, M)
    assert_records_equal(back, s)
    assert back.jammed.dtype == np.bool_


def test_beam_state_round_trip():
    b = records.BeamState(1, 42, 1_999_999_999, -math.pi / 2, math.pi + 0.3, math.radians(30.0), U32_MAX)
    m = cdr(codecs.beam_state_to_msg(b, 0))
    assert_stamp(m, 1_999_999_999, "jammer_0/body")
    assert_records_equal(codecs.msg_to_beam_state(m), b)


@pytest.mark.parametrize("M", [1, 2, 4])
def test_ground_truth_round_trip(M):
    rng = np.random.default_rng(M)
    g = records.GroundTruth(0, 7, 1_999_999_999, rng.uniform(0, 100, size=(M, 2)), rng.uniform(-math.pi, math.pi, M))
    m = cdr(codecs.ground_truth_to_msg(g))
    assert_stamp(m, 1_999_999_999, "world")
    assert len(m.adversaries) == M and all(p.z == 0.0 for p in m.adversaries)
    back = codecs.msg_to_ground_truth(m, M)
    assert_records_equal(back, g)
    assert back.positions.shape == (M, 2)


@pytest.mark.parametrize("event", [records.EPISODE_START, records.EPISODE_END, records.EPISODE_ABORT])
@pytest.mark.parametrize("seed", [0, 41, -2**63, 2**63 - 1])
def test_episode_event_round_trip(event, seed):
    e = records.EpisodeEvent(9, event, 0 if event == records.EPISODE_START else 400, seed, "paper_2v3",
                             1_999_999_999)
    m = cdr(codecs.episode_event_to_msg(e))
    assert_stamp(m, 1_999_999_999, "world")
    assert_records_equal(codecs.msg_to_episode_event(m), e)


def test_episode_event_constants_match_the_message():
    assert (jm.EpisodeEvent.START, jm.EpisodeEvent.END, jm.EpisodeEvent.ABORT) == (
        records.EPISODE_START, records.EPISODE_END, records.EPISODE_ABORT)


# -- decoding validation -------------------------------------------------------------------------
def _bearings_msg(n=2, beam=0.0):
    return codecs.observation_to_msg(records.Observation(0, 0, 0, beam, np.zeros(n), 0.1), 0)


def test_codec_error_is_a_value_error():
    assert issubclass(CodecError, ValueError)


@pytest.mark.parametrize("n", [0, 1, 3])
def test_wrong_number_of_bearings_raises(n):
    with pytest.raises(CodecError, match=r"^bearings has .* expected 2"):
        codecs.msg_to_observation(cdr(_bearings_msg(n)), 2)
    # without an expected size any length decodes
    assert codecs.msg_to_observation(cdr(_bearings_msg(n))).bearings.shape == (n,)


@pytest.mark.parametrize("bearing", [1e300, -1e300, 3.5, -math.pi - 1e-6])
def test_a_bearing_that_is_no_wrapped_angle_raises(bearing):
    """Bearings are wrapped to (-pi, pi]; 1e300 once made an agent's filter divide by zero."""
    m = _bearings_msg(2)
    m.bearings = [bearing, 0.2]
    with pytest.raises(CodecError, match=r"not all angles in \(-pi, pi\]"):
        codecs.msg_to_observation(cdr(m), 2)
    m.bearings = [math.pi, math.nan]  # the limit and a missing one decode
    assert codecs.msg_to_observation(cdr(m), 2).bearings[0] == math.pi


@pytest.mark.parametrize("beam", [math.nan, math.inf, -math.inf])
def test_non_finite_beam_angle_raises(beam):
    with pytest.raises(CodecError, match="beam_angle"):
        codecs.msg_to_observation(cdr(_bearings_msg(2, beam)), 2)


@pytest.mark.parametrize("beam", [math.pi / 2 + 1e-6, -2.0, 3.0])
def test_beam_angle_outside_the_half_plane_raises(beam):
    with pytest.raises(CodecError, match="beam_angle"):
        codecs.msg_to_observation(cdr(_bearings_msg(2, beam)), 2)


@pytest.mark.parametrize("beam", [math.pi / 2, -math.pi / 2, 0.0])
def test_beam_angle_limits_are_accepted(beam):
    assert codecs.msg_to_observation(cdr(_bearings_msg(2, beam)), 2).beam_angle == beam


def test_non_finite_bearings_become_nan():
    m = _bearings_msg(4)
    m.bearings = [0.5, math.inf, -math.inf, math.nan]
    obs = codecs.msg_to_observation(cdr(m), 4)
    assert obs.bearings[0] == 0.5
    assert np.isnan(obs.bearings[1:]).all()


def _jam_status_msg(W=2, M=2):
    return codecs.jam_status_to_msg(records.JamStatus(0, 0, 0, np.zeros(M, bool), np.zeros(M, np.int64),
                                                      np.zeros(W), np.zeros(W)))


@pytest.mark.parametrize("field,W,M", [("rewards", 3, 2), ("rewards", 1, 2), ("beam_angles", 3, 2)])
def test_wrong_number_of_rewards_or_beams_raises(field, W, M):
    m = _jam_status_msg(2, M)
    setattr(m, field, [0.0] * W)
    with pytest.raises(CodecError, match=rf"^{field} has {W} entries, expected 2"):
        codecs.msg_to_jam_status(cdr(m), 2, M)


@pytest.mark.parametrize("M", [1, 3])
def test_wrong_number_of_jammed_entries_raises(M):
    m = _jam_status_msg()
    m.jammed = [True] * M
    with pytest.raises(CodecError, match=rf"^jammed has {M} entries, expected 2"):
        codecs.msg_to_jam_status(cdr(m), 2, 2)
    m = _jam_status_msg()
    m.jammed_by_count = bytes([1] * M)
    with pytest.raises(CodecError, match=rf"^jammed_by_count has {M} entries, expected 2"):
        codecs.msg_to_jam_status(cdr(m), 2, 2)


def test_wrong_belief_input_size_raises():
    d = records.DecisionRecord(0, 0, 0, "jammer_0", np.zeros(5, np.float32), 0.0, 0.0, "v")
    with pytest.raises(CodecError, match="^belief_input has 5 entries, expected 7"):
        codecs.msg_to_decision(cdr(codecs.decision_to_msg(d, 0)), 7)


def test_wrong_ground_truth_sizes_raise():
    g = records.GroundTruth(0, 0, 0, np.zeros((2, 2)), np.zeros(2))
    with pytest.raises(CodecError, match="^adversaries has 2 entries, expected 3"):
        codecs.msg_to_ground_truth(cdr(codecs.ground_truth_to_msg(g)), 3)
    m = codecs.ground_truth_to_msg(g)
    m.headings = [0.0] * 3
    with pytest.raises(CodecError, match="^headings has 3 entries, expected 2"):
        codecs.msg_to_ground_truth(cdr(m), 2)


RUN_ID_MAX = 2**63 - 1  # the largest the simulator draws (and a ROS integer parameter holds)


@pytest.mark.parametrize("run_id", [1, 0x5DEECE66D, RUN_ID_MAX])
def test_run_id_round_trips_in_every_message(run_id):
    """Every message carries the simulator's run id: (run id, episode) names an episode."""
    M, W = 2, 2
    made = [
        (records.Observation(1, 2, 3, 0.0, np.zeros(M), 0.1, run_id), lambda r: codecs.observation_to_msg(r, 0),
         lambda m: codecs.msg_to_observation(m, M)),
        (records.BeamCommand(1, 2, 3, 0.1, 0.1, run_id), lambda r: codecs.command_to_msg(r, 0), codecs.msg_to_command),
        (records.DecisionRecord(1, 2, 3, "jammer_0", np.zeros(5, np.float32), 0.0, 0.0, "v", run_id),
         lambda r: codecs.decision_to_msg(r, 0), codecs.msg_to_decision),
        (records.JamStatus(1, 2, 3, np.zeros(M, bool), np.zeros(M, np.int64), np.zeros(W), np.zeros(W), run_id),
         codecs.jam_status_to_msg, codecs.msg_to_jam_status),
        (records.BeamState(1, 2, 3, 0.0, 0.0, 0.5, 0, run_id), lambda r: codecs.beam_state_to_msg(r, 0),
         codecs.msg_to_beam_state),
        (records.GroundTruth(1, 2, 3, np.zeros((M, 2)), np.zeros(M), run_id), codecs.ground_truth_to_msg,
         codecs.msg_to_ground_truth),
        (records.EpisodeEvent(1, records.EPISODE_END, 400, 7, "paper_2v2", 3, run_id=run_id),
         codecs.episode_event_to_msg, codecs.msg_to_episode_event),
    ]
    for record, encode, decode in made:
        m = cdr(encode(record))
        assert m.run_id == run_id, type(record).__name__
        assert_records_equal(decode(m), record)


@pytest.mark.parametrize("event", [3, 17, 255])
def test_unknown_episode_event_raises(event):
    m = codecs.episode_event_to_msg(records.EpisodeEvent(0, records.EPISODE_START, 0, 0, "paper_2v2"))
    m.event = event
    with pytest.raises(CodecError, match=f"unknown episode event {event}"):
        codecs.msg_to_episode_event(cdr(m))


# -- property test: Observation round trip over random arrays ------------------------------------
# (seeded numpy cases over any size M, jammer and frame, special values at a fixed rate; the
# hypothesis round trip in test_properties.py searches values at a fixed M and shrinks a failure)
_SPECIALS = np.array([math.nan, math.inf, -math.inf, -0.0, 0.0, math.pi, -math.pi, 5e-324, -1e300, 1e300])


def _random_observation(rng):
    M = int(rng.integers(0, 9))
    b = rng.uniform(-math.pi, math.pi, size=M)
    special = rng.random(M) < 0.25
    b[special] = rng.choice(_SPECIALS, size=int(special.sum()))
    episode = int(rng.choice([0, U32_MAX, rng.integers(0, U32_MAX, endpoint=True)]))
    step = int(rng.choice([0, U32_MAX, rng.integers(0, 400)]))
    stamp = int(rng.choice(EDGE_STAMPS)) if rng.random() < 0.3 else int(rng.integers(0, STAMP_MAX_NS, endpoint=True))
    beam = float(rng.choice([math.pi / 2, -math.pi / 2, -0.0, rng.uniform(-math.pi / 2, math.pi / 2)]))
    noise = float(rng.choice([0.0, rng.exponential(0.1)]))
    return records.Observation(episode, step, stamp, beam, b, noise), int(rng.integers(0, 4))


@pytest.mark.parametrize("seed", range(8))
def test_observation_round_trip_property(seed):
    rng = np.random.default_rng(seed)
    for _ in range(100):
        obs, jammer = _random_observation(rng)
        m = cdr(codecs.observation_to_msg(obs, jammer))
        assert_stamp(m, obs.stamp_ns, f"jammer_{jammer}/body")
        if (np.abs(obs.bearings[np.isfinite(obs.bearings)]) > math.pi).any():  # no wrapped angle: refused
            with pytest.raises(CodecError, match="not all angles"):
                codecs.msg_to_observation(m, obs.bearings.size)
            continue
        back = codecs.msg_to_observation(m, obs.bearings.size)
        expected = np.where(np.isfinite(obs.bearings), obs.bearings, np.nan)
        assert_records_equal(back, dataclasses.replace(obs, bearings=expected))
        finite = np.isfinite(obs.bearings)
        # finite bearings are bit-exact (sign of zero included); every non-finite one is NaN (missing)
        assert back.bearings[finite].tobytes() == obs.bearings[finite].tobytes()
        assert np.isnan(back.bearings[~finite]).all()
        assert math.copysign(1.0, back.beam_angle) == math.copysign(1.0, obs.beam_angle)


# -- topic names ---------------------------------------------------------------------------------
def test_jammer_topic_and_namespace():
    assert topics.jammer_namespace(3) == "/jammer_3"
    assert topics.jammer_topic(0, topics.BEARINGS) == "/jammer_0/bearings"
    assert topics.jammer_topic(1, topics.BEAM_COMMAND) == "/jammer_1/beam_command"
    assert topics.jammer_topic(2, topics.DECISION) == "/jammer_2/decision"
    assert topics.jammer_topic(0, topics.BEAM_STATE) == "/jammer_0/beam_state"
    assert topics.jammer_topic(0, topics.RELOAD) == "/jammer_0/reload"
    assert topics.body_frame(1) == "jammer_1/body"


def test_per_jammer_names_are_relative_and_world_names_absolute():
    for name in (topics.BEARINGS, topics.BEAM_COMMAND, topics.DECISION, topics.BEAM_STATE, topics.RELOAD):
        assert not name.startswith("/") and "/" not in name
    for name in (topics.GROUND_TRUTH, topics.JAM_STATUS, topics.EPISODE, topics.MARKERS):
        assert name.startswith("/world/")
    assert topics.CLOCK == "/clock"


@pytest.mark.parametrize("ns,index", [
    ("/jammer_3", 3), ("jammer_3", 3), ("/jammer_3/", 3), ("/jammer_0", 0), ("/jammer_12", 12),
    ("/other", None), ("/", None), ("", None), ("/jammer_", None), ("/jammer_x", None),
    ("/jammer_1/sub", None), ("/robot/jammer_1", None),
])
def test_jammer_index_from_namespace(ns, index):
    assert topics.jammer_index_from_namespace(ns) == index


def test_system_topics():
    names = topics.system_topics(2)
    assert len(names) == 13 and len(set(names)) == 13
    assert all(n.startswith("/") for n in names)
    assert {topics.CLOCK, topics.GROUND_TRUTH, topics.JAM_STATUS, topics.EPISODE, topics.MARKERS} <= set(names)
    per_jammer = [n for n in names if n != topics.CLOCK and not n.startswith("/world/")]
    assert len(per_jammer) == 8
    for w in range(2):
        mine = [n for n in per_jammer if topics.jammer_index_from_namespace(n.rsplit("/", 1)[0]) == w]
        assert sorted(n.rsplit("/", 1)[1] for n in mine) == sorted(
            [topics.BEARINGS, topics.BEAM_COMMAND, topics.DECISION, topics.BEAM_STATE])
        assert all(n.startswith(topics.jammer_namespace(w) + "/") for n in mine)
    assert len(topics.system_topics(3)) == 17


# -- QoS -----------------------------------------------------------------------------------------
def test_episode_qos_is_transient_local_reliable():
    q = topics.qos(topics.EPISODE)
    assert q.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert q.reliability == ReliabilityPolicy.RELIABLE
    assert q.history == HistoryPolicy.KEEP_LAST and q.depth >= 1


@pytest.mark.parametrize("name", [topics.BEARINGS, topics.jammer_topic(1, topics.BEARINGS),
                                  topics.BEAM_COMMAND, topics.DECISION, topics.BEAM_STATE,
                                  topics.JAM_STATUS, topics.GROUND_TRUTH])
def test_lockstep_data_qos_is_reliable_keep_last_deep(name):
    q = topics.qos(name)
    assert q.reliability == ReliabilityPolicy.RELIABLE
    assert q.history == HistoryPolicy.KEEP_LAST
    assert q.depth >= 100
    assert q.durability == DurabilityPolicy.VOLATILE


def test_every_system_topic_is_reliable():
    for name in topics.system_topics(2):
        assert topics.qos(name).reliability == ReliabilityPolicy.RELIABLE, name


def test_encoding_into_a_reused_message_overwrites_every_field():
    """A node refills one message per publisher (``out``): the second step's message must equal a
    freshly encoded one, nothing of the first step left in it (array sizes change too)."""
    rng = np.random.default_rng(3)
    encoders = [
        (lambda k: records.Observation(k, k + 1, 10 * k, 0.1 * k, rng.normal(size=k + 1), 0.1, k), codecs.observation_to_msg,
         (0,)),
        (lambda k: records.BeamCommand(k, k, k, 0.1 * k, -0.1 * k, k), codecs.command_to_msg, (1,)),
        (lambda k: records.DecisionRecord(k, k, k, f"jammer_{k}", rng.normal(size=k + 2).astype(np.float32), 0.1 * k,
                                          -0.5 * k, f"v{k}", k), codecs.decision_to_msg, (0,)),
        (lambda k: records.JamStatus(k, k, k, rng.random(k + 1) > 0.5, rng.integers(0, 3, k + 1), rng.normal(size=2),
                                     rng.normal(size=2), k), codecs.jam_status_to_msg, ()),
        (lambda k: records.BeamState(k, k, k, 0.1 * k, 0.2 * k, 0.5, k, k), codecs.beam_state_to_msg, (1,)),
        (lambda k: records.GroundTruth(k, k, k, rng.normal(size=(k + 1, 2)), rng.normal(size=k + 1), k),
         codecs.ground_truth_to_msg, ()),
    ]
    for make, encode, args in encoders:
        reused = encode(make(1), *args)
        second = make(2)
        assert encode(second, *args, reused) is reused
        assert reused == encode(second, *args), encode.__name__  # field by field (CDR padding bytes are not set)
