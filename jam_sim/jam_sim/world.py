"""The batched jamming world (SPEC.md sections 1-3): E environments stepped as arrays.

E = 1 runs the very same kernels. Each environment owns its random streams (see rng.py), so a
batch reproduces single runs with the same per-environment seeds.

Timing of one step t -> t+1: every jammer adds its action to its beam angle (clipped to
[-pi/2, pi/2]); the adversaries move; the jam condition and rewards are evaluated with the new beams
and the new positions; the new noisy bearings are the observation for the next decision.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from .angles import BEAM_LIMIT, TWO_PI, wrap_scalar
from .config import ScenarioConfig
from .rng import STREAM_SENSING, STREAM_WORLD, normal, stream_seeds, uniform

ACTION_STRAIGHT, ACTION_LEFT, ACTION_RIGHT = 0, 1, 2
ACTION_NAMES = ("straight", "left", "right")
# How an adversary chose its action this step (diagnostics for tests and debugging).
KIND_REPEAT, KIND_AIM, KIND_RANDOM = 0, 1, 2


@dataclass
class Geometry:
    """Static per-jammer geometry: positions (W, 2), facings (W,) and frame sign (W,)."""

    positions: np.ndarray
    facings: np.ndarray
    signs: np.ndarray  # +1: rotated body frame; -1: reflected (the `mirror` convention)

    @classmethod
    def from_config(cls, cfg: ScenarioConfig) -> "Geometry":
        pos = np.array([j.position for j in cfg.world.jammers], dtype=np.float64)
        fac = np.array([j.facing for j in cfg.world.jammers], dtype=np.float64)
        signs = np.ones(len(fac))
        if cfg.sensing.frame == "mirror":
            # Jammers that face the -x half-plane see the region reflected, so "left" in every
            # jammer's frame is the same side of the region (north for the default pair).
            signs[np.cos(fac) < -1e-12] = -1.0
        return cls(pos, fac, signs)

    def beam_world_angle(self, beam_body: np.ndarray) -> np.ndarray:
        """World-frame beam direction for body-frame beam angles (..., W)."""
        return self.facings + self.signs * beam_body


@dataclass
class StepResult:
    bearings: np.ndarray  # (E, W, M) noisy body-frame bearings for the next decision
    rewards: np.ndarray  # (E, W)
    jammed: np.ndarray  # (E, W, M) bool: adversary inside jammer w's beam
    jammed_any: np.ndarray  # (E, M) bool: jammed by at least one jammer
    beams: np.ndarray  # (E, W) body-frame beam angles now in force
    done: np.ndarray  # (E,) bool: episode length reached
    adversary_actions: np.ndarray  # (E, M) int8
    decision_kinds: np.ndarray  # (E, M) int8: KIND_REPEAT / KIND_AIM / KIND_RANDOM


@nb.njit(cache=True)
def _true_bearings(pos, jam_pos, facings, signs, out):
    """Noise-free body-frame bearings: out[e, w, i]."""
    E, M = pos.shape[0], pos.shape[1]
    W = jam_pos.shape[0]
    for e in range(E):
        for w in range(W):
            for i in range(M):
                th = math.atan2(pos[e, i, 1] - jam_pos[w, 1], pos[e, i, 0] - jam_pos[w, 0])
                out[e, w, i] = wrap_scalar(signs[w] * (th - facings[w]))


@nb.njit(cache=True)
def _observe(pos, jam_pos, facings, signs, noise_std, sense_rng, out):
    _true_bearings(pos, jam_pos, facings, signs, out)
    if noise_std > 0.0:
        _add_noise(out, noise_std, sense_rng)


@nb.njit(cache=True)
def _aim_action(px, py, heading, tx, ty, turn):
    """The action whose new heading points closest to (tx, ty); ties go to the lower index."""
    want = math.atan2(ty - py, tx - px)
    best, best_err = 0, 1e300
    for a in range(3):
        d = 0.0 if a == 0 else (turn if a == 1 else -turn)
        err = abs(wrap_scalar(heading + d - want))
        if err < best_err - 1e-12:
            best, best_err = a, err
    return best


@nb.njit(cache=True)
def _move_beams(beams, deltas, max_slew):
    """Add each (slew-limited) action to its beam, clipped to the front half-plane; NaN holds."""
    E, W = beams.shape
    for e in range(E):
        for w in range(W):
            d = deltas[e, w]
            if d != d:  # NaN action: hold the beam
                d = 0.0
            d = min(max(d, -max_slew), max_slew)
            beams[e, w] = min(max(beams[e, w] + d, -BEAM_LIMIT), BEAM_LIMIT)


@nb.njit(cache=True)
def _move_adversaries(e, pos, heading, prev_action, world_rng, turn, repeat_prob, aim_prob, follow_distance,
                      region, step_length, out_actions, out_kinds):
    """Environment e: every adversary decides on the state at time t, then all move (clipped to the region)."""
    M = pos.shape[1]
    lx, ly, lh = pos[e, 0, 0], pos[e, 0, 1], heading[e, 0]
    tx = lx - follow_distance * math.cos(lh)
    ty = ly - follow_distance * math.sin(lh)
    for i in range(M):
        if uniform(world_rng[e], 0) < repeat_prob:
            a, kind = prev_action[e, i], 0
        elif i > 0 and uniform(world_rng[e], 0) < aim_prob:
            a, kind = _aim_action(pos[e, i, 0], pos[e, i, 1], heading[e, i], tx, ty, turn), 1
        else:
            a, kind = min(int(uniform(world_rng[e], 0) * 3.0), 2), 2
        out_actions[e, i] = a
        out_kinds[e, i] = kind
    for i in range(M):
        a = out_actions[e, i]
        prev_action[e, i] = a
        h = wrap_scalar(heading[e, i] + (0.0 if a == 0 else (turn if a == 1 else -turn)))
        heading[e, i] = h
        pos[e, i, 0] = min(max(pos[e, i, 0] + step_length * math.cos(h), 0.0), region)
        pos[e, i, 1] = min(max(pos[e, i, 1] + step_length * math.sin(h), 0.0), region)


@nb.njit(cache=True)
def _jam_and_reward(bearings, beams, half_width, team_reward, out_rewards, out_jammed, out_jammed_any):
    """The jam condition (paper eq. 1) in body frames and the rewards (paper Table I)."""
    E, W, M = bearings.shape
    for e in range(E):
        n_any = 0
        for i in range(M):
            hit = False
            for w in range(W):
                j = abs(wrap_scalar(bearings[e, w, i] - beams[e, w])) <= half_width
                out_jammed[e, w, i] = j
                hit = hit or j
            out_jammed_any[e, i] = hit
            n_any += 1 if hit else 0
        for w in range(W):
            k = n_any
            if not team_reward:
                k = 0
                for i in range(M):
                    k += 1 if out_jammed[e, w, i] else 0
            out_rewards[e, w] = float(k) if k >= 1 else -float(M)


@nb.njit(cache=True)
def _add_noise(bearings, noise_std, sense_rng):
    E, W, M = bearings.shape
    for e in range(E):
        for w in range(W):
            for i in range(M):
                bearings[e, w, i] = wrap_scalar(bearings[e, w, i] + noise_std * normal(sense_rng[e], 0))


@nb.njit(cache=True)
def _step_kernel(
    pos, heading, prev_action, beams, deltas, world_rng, sense_rng,
    jam_pos, facings, signs, half_width, max_slew, turn, repeat_prob, aim_prob, follow_distance,
    region, step_length, noise_std, team_reward,
    out_bearings, out_rewards, out_jammed, out_jammed_any, out_actions, out_kinds,
):
    _move_beams(beams, deltas, max_slew)
    for e in range(pos.shape[0]):  # each environment's own world stream: the order across e is free
        _move_adversaries(e, pos, heading, prev_action, world_rng, turn, repeat_prob, aim_prob, follow_distance,
                          region, step_length, out_actions, out_kinds)
    _true_bearings(pos, jam_pos, facings, signs, out_bearings)
    _jam_and_reward(out_bearings, beams, half_width, team_reward, out_rewards, out_jammed, out_jammed_any)
    if noise_std > 0.0:  # the next observation
        _add_noise(out_bearings, noise_std, sense_rng)


class BatchedWorld:
    """E independent environments of one scenario, stepped together."""

    def __init__(self, cfg: ScenarioConfig, num_envs: int = 1):
        if num_envs < 1:
            raise ValueError("num_envs must be >= 1")
        self.cfg = cfg
        self.num_envs = E = int(num_envs)
        self.W, self.M = cfg.num_jammers, cfg.num_adversaries
        self.geometry = Geometry.from_config(cfg)
        self.pos = np.zeros((E, self.M, 2))
        self.heading = np.zeros((E, self.M))
        self.prev_action = np.zeros((E, self.M), dtype=np.int64)
        self.beams = np.zeros((E, self.W))
        self.t = np.zeros(E, dtype=np.int64)
        self.world_rng = np.zeros((E, 1), dtype=np.uint64)
        self.sense_rng = np.zeros((E, 1), dtype=np.uint64)
        self.seeds = np.zeros(E, dtype=np.int64)

    # -- lifecycle -------------------------------------------------------------------------
    def initial_positions(self) -> np.ndarray:
        w = self.cfg.world
        p = np.zeros((self.M, 2))
        p[0] = w.leader_start
        for i in range(1, self.M):
            p[i] = (w.follower_start[0], w.follower_start[1] - (i - 1) * w.follower_spacing)
        return np.clip(p, 0.0, w.region_size)  # a no-op for a checked configuration (every start inside)

    def reset(self, seeds) -> np.ndarray:
        """Start every environment anew (``seeds``: one per environment, or one for all); returns the
        first bearings (E, W, M)."""
        seeds = np.asarray(seeds, dtype=np.int64)
        if seeds.size not in (1, self.num_envs):
            raise ValueError(f"reset takes one seed per environment ({self.num_envs}) or one for all, got {seeds.size}")
        seeds = np.broadcast_to(seeds.reshape(-1), (self.num_envs,)).copy()
        self.seeds[:] = seeds
        self.world_rng[:] = stream_seeds(seeds, STREAM_WORLD)
        self.sense_rng[:] = stream_seeds(seeds, STREAM_SENSING)
        self.pos[:] = self.initial_positions()[None]
        self.heading[:] = _initial_headings(self.world_rng, self.M)
        self.prev_action[:] = ACTION_STRAIGHT  # before the first step the "previous action" is straight
        self.beams[:] = 0.0
        self.t[:] = 0
        return self.observe()

    def observe(self) -> np.ndarray:
        out = np.empty((self.num_envs, self.W, self.M))
        g = self.geometry
        _observe(self.pos, g.positions, g.facings, g.signs, self.cfg.sensing.bearing_noise_std, self.sense_rng, out)
        return out

    def true_bearings(self) -> np.ndarray:
        out = np.empty((self.num_envs, self.W, self.M))
        g = self.geometry
        _true_bearings(self.pos, g.positions, g.facings, g.signs, out)
        return out

    def step(self, deltas: np.ndarray) -> StepResult:
        """Apply beam actions (E, W) in radians and advance every environment one step."""
        deltas = np.asarray(deltas, dtype=np.float64)
        if deltas.shape != (self.num_envs, self.W):
            raise ValueError(f"actions must have shape {(self.num_envs, self.W)}, got {deltas.shape}")
        E, W, M = self.num_envs, self.W, self.M
        cfg, g = self.cfg, self.geometry
        out = StepResult(
            bearings=np.empty((E, W, M)), rewards=np.empty((E, W)), jammed=np.empty((E, W, M), dtype=np.bool_),
            jammed_any=np.empty((E, M), dtype=np.bool_), beams=self.beams, done=np.empty(E, dtype=np.bool_),
            adversary_actions=np.empty((E, M), dtype=np.int8), decision_kinds=np.empty((E, M), dtype=np.int8),
        )
        _step_kernel(
            self.pos, self.heading, self.prev_action, self.beams, deltas, self.world_rng, self.sense_rng,
            g.positions, g.facings, g.signs, cfg.beam.half_width, cfg.beam.max_slew, math.radians(cfg.world.turn_angle_deg),
            cfg.world.repeat_prob, cfg.world.follower_aim_prob, cfg.world.follow_distance, cfg.world.region_size,
            cfg.world.step_length, cfg.sensing.bearing_noise_std, cfg.reward.mode == "team",
            out.bearings, out.rewards, out.jammed, out.jammed_any, out.adversary_actions, out.decision_kinds,
        )
        self.t += 1
        out.beams = self.beams.copy()
        out.done[:] = self.t >= cfg.world.episode_steps
        return out


@nb.njit(cache=True)
def _initial_headings(world_rng, M):
    E = world_rng.shape[0]
    out = np.empty((E, M))
    for e in range(E):
        for i in range(M):
            out[e, i] = wrap_scalar(TWO_PI * uniform(world_rng[e], 0))
    return out


def global_state(cfg: ScenarioConfig, positions: np.ndarray, beams: np.ndarray, step: int) -> np.ndarray:
    """The true state a centralized critic may see at the decision of step ``step`` (training only).

    positions (..., M, 2) before the step, beams (..., W) before the action -> (..., 2M + W + 1)
    float32: positions scaled to [-1, 1], beams divided by pi/2, and the fraction of the episode
    gone (a time-limited episode's value depends on the steps left).
    """
    size = cfg.world.region_size
    pos = np.asarray(positions, dtype=np.float64)
    lead = pos.shape[:-2]
    parts = [(2.0 * pos / size - 1.0).reshape(*lead, -1), np.asarray(beams, dtype=np.float64) / BEAM_LIMIT,
             np.full((*lead, 1), step / cfg.world.episode_steps)]
    return np.concatenate(parts, axis=-1).astype(np.float32)


def global_state_dim(cfg: ScenarioConfig) -> int:
    return 2 * cfg.num_adversaries + cfg.num_jammers + 1


def team_rewards(jammed_any: np.ndarray, num_jammers: int, all_jammed_bonus: bool = False) -> np.ndarray:
    """The team reward of SPEC.md section 3 from jam flags (..., M) by any jammer: k jammed (k >= 1)
    else -M, the same for every jammer -> (..., W). ``all_jammed_bonus``: M more when all M are
    jammed (with more adversaries than jammers, all jammed otherwise pays one point more than all
    but one, although it is the event the metric counts)."""
    jammed_any = np.asarray(jammed_any, dtype=bool)
    M = jammed_any.shape[-1]
    k = jammed_any.sum(axis=-1).astype(np.float64)
    r = np.where(k >= 1, k, -float(M))
    if all_jammed_bonus:
        r = r + np.where(k == M, float(M), 0.0)
    return np.repeat(r[..., None], num_jammers, axis=-1)
