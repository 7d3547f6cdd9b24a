"""Property-based tests (hypothesis): the codecs for arbitrary field values, and the agent's
acceptance rules for arbitrary (episode, step) sequences, hostile ones included.

In-process (no ROS processes); the codec part needs the generated jam_interfaces messages.
"""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jam_agent.agent_core import MAX_EPISODE_ADVANCE, AgentCore
from jam_contract import records
from jam_sim.config import load_scenario

U32 = st.integers(0, 2**32 - 1)
STAMP_NS = st.integers(0, (2**31 - 1) * 1_000_000_000 + 999_999_999)
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=64)
CFG = load_scenario("paper_2v2")
M = CFG.num_adversaries
SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _codecs():
    pytest.importorskip("rclpy")
    jm = pytest.importorskip("jam_interfaces.msg")
    if not hasattr(jm, "Bearings"):
        pytest.skip("generated jam_interfaces messages not found: source env.sh")
    from rclpy.serialization import deserialize_message, serialize_message

    from jam_contract import codecs
    return codecs, lambda msg: deserialize_message(serialize_message(msg), type(msg))


def _same_float(a, b) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


# -- codecs ------------------------------------------------------------------------------------
@SETTINGS
@given(episode=U32, step=U32, stamp=STAMP_NS, beam=st.floats(-math.pi / 2, math.pi / 2),
       bearings=st.lists(st.one_of(st.floats(-math.pi, math.pi), st.sampled_from([math.nan, math.inf, -math.inf])),
                         min_size=M, max_size=M), noise=ANY_FLOAT)
def test_bearings_round_trip_any_values(episode, step, stamp, beam, bearings, noise):
    codecs, wire = _codecs()
    obs = records.Observation(episode, step, stamp, beam, np.array(bearings), noise)
    got = codecs.msg_to_observation(wire(codecs.observation_to_msg(obs, 0)), M)
    assert (got.episode, got.step, got.stamp_ns, got.beam_angle) == (episode, step, stamp, beam)
    assert _same_float(got.noise_std, noise)
    # non-finite bearings arrive as NaN (missing), finite ones exactly
    want = [b if math.isfinite(b) else math.nan for b in bearings]
    assert all(_same_float(g, w) for g, w in zip(got.bearings.tolist(), want))


@SETTINGS
@given(beam=ANY_FLOAT, bearings=st.lists(ANY_FLOAT, max_size=6))
def test_decoding_any_bearings_message_gives_a_record_or_a_codec_error(beam, bearings):
    codecs, wire = _codecs()
    from jam_interfaces.msg import Bearings

    msg = Bearings(beam_angle=beam, bearings=bearings)
    try:
        obs = codecs.msg_to_observation(wire(msg), M)
    except codecs.CodecError:
        assert len(bearings) != M or not (math.isfinite(beam) and abs(beam) <= math.pi / 2) or any(
            math.isfinite(b) and abs(b) > math.pi for b in bearings)
    else:
        assert obs.bearings.shape == (M,) and math.isfinite(obs.beam_angle)
        assert np.all(np.isnan(obs.bearings) | (np.abs(obs.bearings) <= math.pi + 1e-9))


@SETTINGS
@given(episode=U32, step=U32, stamp=STAMP_NS, delta=ANY_FLOAT, beam=ANY_FLOAT)
def test_beam_command_round_trip_any_values(episode, step, stamp, delta, beam):
    codecs, wire = _codecs()
    cmd = records.BeamCommand(episode, step, stamp, delta, beam)
    got = codecs.msg_to_command(wire(codecs.command_to_msg(cmd, 1)))
    assert (got.episode, got.step, got.stamp_ns) == (episode, step, stamp)
    assert _same_float(got.delta, delta) and _same_float(got.beam_angle, beam)


# -- the agent's acceptance rules --------------------------------------------------------------
@pytest.fixture(scope="module")
def agent():
    return AgentCore(CFG, 0, 0)


RUN = 7  # the run the tests' well-behaved simulator is in


def _obs(episode, step, run_id=RUN):
    return records.Observation(episode, step, 0, 0.0, np.array([0.1, -0.2]), CFG.sensing.bearing_noise_std, run_id)


# (run id, episode, step): mostly one run, sometimes another (a restarted or a hostile simulator)
RUN_IDS = st.one_of(st.just(RUN), st.just(RUN), st.integers(0, 2**64 - 1))
HOSTILE = st.lists(st.tuples(RUN_IDS, U32, U32), min_size=1, max_size=25)


@SETTINGS
@given(messages=HOSTILE)
def test_no_message_sequence_silences_the_agent(agent, messages):
    """Whatever arrives, nothing raises, every message is either decided on or counted as
    rejected, within a run the episode only moves forward by a bounded amount, and the next run of
    a well-behaved simulator is decided on from its first step."""
    agent.run_id, agent.episode, agent.last_step, agent.rejected = None, None, -1, {}
    agent.counters.update(received=0, decisions=0)
    for run_id, episode, step in messages:
        run_before, before = agent.run_id, agent.episode
        agent.decide(_obs(episode, step, run_id))
        if agent.run_id == run_before and before is not None:  # a new run numbers its episodes afresh
            assert before <= agent.episode <= before + MAX_EPISODE_ADVANCE
        assert agent.episode is None or 0 <= agent.last_step < CFG.world.episode_steps
    dropping = ("stale episode", "stale or out-of-order step", "step out of range", "episode out of range")
    dropped = sum(agent.rejected.get(reason, 0) for reason in dropping)
    assert agent.counters["received"] == len(messages) == agent.counters["decisions"] + dropped
    assert agent.episode is None or agent.episode in {e for _, e, s in messages if s < CFG.world.episode_steps}
    before = agent.counters["decisions"]
    for t in range(3):  # a simulator started afresh (its own run id) from episode 0
        assert agent.decide(_obs(0, t, run_id=2**64 - 1 if agent.run_id != 2**64 - 1 else 1)) is not None
    assert agent.counters["decisions"] == before + 3


@SETTINGS
@given(episode=st.integers(MAX_EPISODE_ADVANCE + 1, 2**32 - 1), step=U32)
def test_an_episode_far_ahead_is_rejected_not_adopted(agent, episode, step):
    agent.run_id, agent.episode, agent.last_step, agent.rejected = RUN, 0, 5, {}
    assert agent.decide(_obs(episode, step % CFG.world.episode_steps)) is None
    assert agent.episode == 0 and agent.rejected == {"episode out of range": 1}
    assert agent.decide(_obs(0, 6)) is not None  # the run goes on


@SETTINGS
@given(step=st.integers(CFG.world.episode_steps, 2**32 - 1))
def test_a_step_beyond_the_episode_is_rejected_not_adopted(agent, step):
    agent.run_id, agent.episode, agent.last_step, agent.rejected = RUN, 3, 10, {}
    assert agent.decide(_obs(3, step)) is None
    assert agent.last_step == 10 and agent.rejected == {"step out of range": 1}
    assert agent.decide(_obs(3, 11)) is not None


# -- the beam rule: one agent's scalar path is the batched rule --------------------------------
@SETTINGS
@given(beam=st.floats(-4.0, 4.0), action=st.one_of(st.floats(-10.0, 10.0), st.just(math.nan)),
       max_slew=st.sampled_from([math.inf, 0.05, 0.5, 3.0]))
def test_apply_action_on_scalars_equals_the_batched_rule(beam, action, max_slew):
    from jam_agent.acting import apply_action

    assert apply_action(beam, action, max_slew) == apply_action(np.array([beam]), np.array([action]), max_slew)[0]
