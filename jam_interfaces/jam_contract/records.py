"""Plain records exchanged over the topics: what the codecs produce and consume.

They carry no ROS types, so the trainer can build the very same records from a bag or from the
in-process collector. Angles in radians; body frame unless the name says world.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

EPISODE_START, EPISODE_END, EPISODE_ABORT = 0, 1, 2


def sec_nanosec(ns: int) -> tuple[int, int]:
    """The one split of a time in nanoseconds into (sec, nanosec), as builtin_interfaces/Time holds it."""
    return divmod(int(ns), 1_000_000_000)


def json_safe(obj):
    """``obj`` with every non-finite float as None (JSON has no NaN or infinity: the summaries and
    --json outputs stay readable by any JSON reader)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


@dataclass(frozen=True)
class Observation:
    """What one jammer observes at a step: its exact beam angle and noisy bearings (NaN = missing)."""

    episode: int
    step: int
    stamp_ns: int
    beam_angle: float
    bearings: np.ndarray  # (M,)
    noise_std: float = 0.0
    run_id: int = 0  # the simulator run (0: none, e.g. the in-process path)


@dataclass(frozen=True)
class BeamCommand:
    episode: int
    step: int
    stamp_ns: int
    delta: float  # the action, added to the beam angle
    beam_angle: float  # the commanded angle after clipping
    run_id: int = 0  # the simulator run (0: none, e.g. the in-process path)


@dataclass(frozen=True)
class DecisionRecord:
    """Everything the trainer needs from one agent's decision."""

    episode: int
    step: int
    stamp_ns: int
    agent: str
    belief_input: np.ndarray  # (D,) float32
    action: float
    log_prob: float
    policy_version: str
    run_id: int = 0  # the simulator run (0: none, e.g. the in-process path)


@dataclass(frozen=True)
class JamStatus:
    """The outcome of one step: jam flags per adversary, rewards and beams per jammer."""

    episode: int
    step: int
    stamp_ns: int
    jammed: np.ndarray  # (M,) bool, by any jammer
    jammed_by_count: np.ndarray  # (M,) int
    rewards: np.ndarray  # (W,)
    beam_angles: np.ndarray  # (W,) body frame, the beams of this step
    run_id: int = 0  # the simulator run (0: none, e.g. the in-process path)


@dataclass(frozen=True)
class BeamState:
    episode: int
    step: int
    stamp_ns: int
    beam_angle: float
    beam_angle_world: float
    beamwidth: float
    missed_commands: int
    run_id: int = 0  # the simulator run (0: none, e.g. the in-process path)


@dataclass(frozen=True)
class GroundTruth:
    episode: int
    step: int
    stamp_ns: int
    positions: np.ndarray  # (M, 2) world frame, after the step
    headings: np.ndarray  # (M,) world frame
    run_id: int = 0  # the simulator run (0: none, e.g. the in-process path)


@dataclass(frozen=True)
class EpisodeEvent:
    episode: int
    event: int  # EPISODE_START / EPISODE_END / EPISODE_ABORT
    steps: int
    seed: int
    scenario: str
    stamp_ns: int = 0
    extra: dict = field(default_factory=dict)
    run_id: int = 0  # the simulator run (0: none, e.g. the in-process path)
