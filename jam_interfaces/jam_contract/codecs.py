"""Codecs: jam_interfaces messages <-> the records of jam_contract.records.

Decoding validates: a message that does not fit the scenario (wrong array sizes, a non-finite
beam angle) raises CodecError with the reason, so a node can log and count the rejection.
Encoding fills ``out`` when given: a node keeps one message per publisher and refills it every step
(rclpy copies a message when it publishes it), which spares the generated constructors - about a
third of the simulator's Python time per lockstep step.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from jam_interfaces import msg as jm

from . import records as r
from .angles import ANGLE_TOLERANCE, BEAM_LIMIT, BEARING_LIMIT
from .topics import body_frame


class CodecError(ValueError):
    """A message that cannot become a record; the message says why."""


def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    sec, nanosec = r.sec_nanosec(ns)
    return Time(sec=sec, nanosec=nanosec)


def _header(msg, stamp_ns: int, frame: str):
    # the fresh message's own stamp, set in place: one rosidl object fewer per message sent
    msg.header.stamp.sec, msg.header.stamp.nanosec = r.sec_nanosec(stamp_ns)
    msg.header.frame_id = frame
    return msg


def _f64(values) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=np.float64).ravel()]


def _array(values, n: int | None, what: str, dtype=np.float64) -> np.ndarray:
    a = np.asarray(values, dtype=dtype)
    if n is not None and a.shape != (n,):
        raise CodecError(f"{what} has {a.size} entries, expected {n}")
    return a


# -- Bearings -------------------------------------------------------------------------------------
def observation_to_msg(obs: r.Observation, jammer: int, out: jm.Bearings | None = None) -> jm.Bearings:
    m = _header(jm.Bearings() if out is None else out, obs.stamp_ns, body_frame(jammer))
    m.run_id, m.episode, m.step = int(obs.run_id), int(obs.episode), int(obs.step)
    m.beam_angle = float(obs.beam_angle)
    m.bearings = _f64(obs.bearings)
    m.noise_std = float(obs.noise_std)
    return m


def msg_to_observation(m: jm.Bearings, num_adversaries: int | None = None) -> r.Observation:
    """Non-finite bearings become NaN (missing: the filter predicts only); a bad size raises."""
    bearings = _array(m.bearings, num_adversaries, "bearings")
    if not math.isfinite(m.beam_angle) or abs(m.beam_angle) > BEAM_LIMIT + ANGLE_TOLERANCE:
        raise CodecError(f"beam_angle {m.beam_angle!r} is not a finite angle in [-pi/2, pi/2]")
    bearings = np.where(np.isfinite(bearings), bearings, np.nan)
    if (np.abs(bearings) > BEARING_LIMIT).any():  # NaN compares False: missing stays missing
        raise CodecError(f"bearings {[float(b) for b in bearings]} are not all angles in (-pi, pi] (or missing)")
    return r.Observation(int(m.episode), int(m.step), stamp_to_ns(m.header.stamp), float(m.beam_angle),
                         bearings, float(m.noise_std), int(m.run_id))


# -- BeamCommand ----------------------------------------------------------------------------------
def command_to_msg(c: r.BeamCommand, jammer: int, out: jm.BeamCommand | None = None) -> jm.BeamCommand:
    m = _header(jm.BeamCommand() if out is None else out, c.stamp_ns, body_frame(jammer))
    m.run_id, m.episode, m.step = int(c.run_id), int(c.episode), int(c.step)
    m.delta, m.beam_angle = float(c.delta), float(c.beam_angle)
    return m


def msg_to_command(m: jm.BeamCommand) -> r.BeamCommand:
    return r.BeamCommand(int(m.episode), int(m.step), stamp_to_ns(m.header.stamp), float(m.delta),
                         float(m.beam_angle), int(m.run_id))


# -- DecisionRecord -------------------------------------------------------------------------------
def decision_to_msg(d: r.DecisionRecord, jammer: int, out: jm.DecisionRecord | None = None) -> jm.DecisionRecord:
    m = _header(jm.DecisionRecord() if out is None else out, d.stamp_ns, body_frame(jammer))
    m.run_id, m.episode, m.step, m.agent = int(d.run_id), int(d.episode), int(d.step), str(d.agent)
    m.belief_input = [float(v) for v in np.asarray(d.belief_input, dtype=np.float32).ravel()]
    m.action, m.log_prob, m.policy_version = float(d.action), float(d.log_prob), str(d.policy_version)
    return m


def msg_to_decision(m: jm.DecisionRecord, input_dim: int | None = None) -> r.DecisionRecord:
    x = _array(m.belief_input, input_dim, "belief_input", np.float32)
    return r.DecisionRecord(int(m.episode), int(m.step), stamp_to_ns(m.header.stamp), m.agent, x,
                            float(m.action), float(m.log_prob), m.policy_version, int(m.run_id))


# -- JamStatus ------------------------------------------------------------------------------------
def jam_status_to_msg(s: r.JamStatus, out: jm.JamStatus | None = None) -> jm.JamStatus:
    m = _header(jm.JamStatus() if out is None else out, s.stamp_ns, "world")
    m.run_id, m.episode, m.step = int(s.run_id), int(s.episode), int(s.step)
    m.jammed = [bool(v) for v in np.asarray(s.jammed).ravel()]
    m.jammed_by_count = bytes(int(v) for v in np.asarray(s.jammed_by_count).ravel())
    m.rewards = _f64(s.rewards)
    m.beam_angles = _f64(s.beam_angles)
    return m


def msg_to_jam_status(m: jm.JamStatus, num_jammers: int | None = None,
                      num_adversaries: int | None = None) -> r.JamStatus:
    return r.JamStatus(
        int(m.episode), int(m.step), stamp_to_ns(m.header.stamp),
        _array(m.jammed, num_adversaries, "jammed", bool),
        _array(list(m.jammed_by_count), num_adversaries, "jammed_by_count", np.int64),
        _array(m.rewards, num_jammers, "rewards"), _array(m.beam_angles, num_jammers, "beam_angles"), int(m.run_id))


# -- BeamState ------------------------------------------------------------------------------------
def beam_state_to_msg(b: r.BeamState, jammer: int, out: jm.BeamState | None = None) -> jm.BeamState:
    m = _header(jm.BeamState() if out is None else out, b.stamp_ns, body_frame(jammer))
    m.run_id, m.episode, m.step = int(b.run_id), int(b.episode), int(b.step)
    m.beam_angle, m.beam_angle_world, m.beamwidth = float(b.beam_angle), float(b.beam_angle_world), float(b.beamwidth)
    m.missed_commands = int(b.missed_commands)
    return m


def msg_to_beam_state(m: jm.BeamState) -> r.BeamState:
    return r.BeamState(int(m.episode), int(m.step), stamp_to_ns(m.header.stamp), float(m.beam_angle),
                       float(m.beam_angle_world), float(m.beamwidth), int(m.missed_commands), int(m.run_id))


# -- GroundTruth ----------------------------------------------------------------------------------
def ground_truth_to_msg(g: r.GroundTruth, out: jm.GroundTruth | None = None) -> jm.GroundTruth:
    m = _header(jm.GroundTruth() if out is None else out, g.stamp_ns, "world")
    m.run_id, m.episode, m.step = int(g.run_id), int(g.episode), int(g.step)
    m.adversaries = [Point(x=float(x), y=float(y), z=0.0) for x, y in np.asarray(g.positions).reshape(-1, 2)]
    m.headings = _f64(g.headings)
    return m


def msg_to_ground_truth(m: jm.GroundTruth, num_adversaries: int | None = None) -> r.GroundTruth:
    pos = np.array([[p.x, p.y] for p in m.adversaries], dtype=np.float64).reshape(-1, 2)
    if num_adversaries is not None and pos.shape[0] != num_adversaries:
        raise CodecError(f"adversaries has {pos.shape[0]} entries, expected {num_adversaries}")
    return r.GroundTruth(int(m.episode), int(m.step), stamp_to_ns(m.header.stamp), pos,
                         _array(m.headings, pos.shape[0], "headings"), int(m.run_id))


# -- EpisodeEvent ---------------------------------------------------------------------------------
def episode_event_to_msg(e: r.EpisodeEvent) -> jm.EpisodeEvent:
    m = _header(jm.EpisodeEvent(), e.stamp_ns, "world")
    m.run_id, m.episode, m.event, m.steps = int(e.run_id), int(e.episode), int(e.event), int(e.steps)
    m.seed, m.scenario = int(e.seed), e.scenario
    return m


def msg_to_episode_event(m: jm.EpisodeEvent) -> r.EpisodeEvent:
    if m.event not in (r.EPISODE_START, r.EPISODE_END, r.EPISODE_ABORT):
        raise CodecError(f"unknown episode event {m.event}")
    return r.EpisodeEvent(int(m.episode), int(m.event), int(m.steps), int(m.seed), m.scenario,
                          stamp_to_ns(m.header.stamp), run_id=int(m.run_id))


TAKES_OVER = "takes over at "


def takes_over_message(run_id: int, episode: int, step: int) -> str:
    """A Reload COMMIT's answer: where the staged policy takes over, the step counted within its
    episode (a step past an episode's end counts on into the next ones)."""
    return f"{TAKES_OVER}episode {episode} step {step} (run {run_id:#x})"


def takes_over_at(message: str) -> Optional[str]:
    """"episode E step S" of a takes_over_message, else None."""
    return message[len(TAKES_OVER):].split(" (run")[0] if message.startswith(TAKES_OVER) else None
