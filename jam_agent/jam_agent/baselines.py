"""The baseline controllers: random (beam uniform in the front half-plane each step), fixed (beam
straight ahead), heuristic (hand-written, decentralized, on its own particle filters), heuristic_unowned
(the heuristic, also covering the adversaries no jammer owns when they fit with its own), and oracle -
CENTRALIZED: it sees the true positions of every adversary and sets all beams jointly; an upper
bound, not a decentralized strategy.

Each has the interface of a JammerTeam, as jam_agent.episodes.run_episode_batch drives it:
reset(seeds) and decide(bearings, beams, world) -> actions. They need the world and the filters
only; which strategy is which (and its label) is jam_training.strategies.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from jam_agent.particle_filter import BatchedParticleFilter
from jam_sim.angles import BEAM_LIMIT, wrap
from jam_sim.config import ScenarioConfig
from jam_sim.rng import STREAM_POLICY, stream_seed, uniform


@dataclass
class Actions:
    actions: np.ndarray  # (E, W)


def _to_beam(target: np.ndarray, beams: np.ndarray) -> Actions:
    return Actions(np.clip(target, -BEAM_LIMIT, BEAM_LIMIT) - beams)


class RandomBeam:
    def __init__(self, cfg: ScenarioConfig, num_envs: int):
        self.E, self.W = num_envs, cfg.num_jammers
        self.rng = np.zeros(self.E * self.W, dtype=np.uint64)

    def reset(self, seeds):
        self.rng[:] = [stream_seed(int(s), STREAM_POLICY, w) for s in np.broadcast_to(seeds, (self.E,))
                       for w in range(self.W)]

    def decide(self, bearings, beams, world=None):
        u = np.array([uniform(self.rng, b) for b in range(self.E * self.W)]).reshape(self.E, self.W)
        return _to_beam((2 * u - 1) * BEAM_LIMIT, beams)


class FixedBeam:
    def __init__(self, cfg: ScenarioConfig, num_envs: int):
        pass

    def reset(self, seeds):
        pass

    def decide(self, bearings, beams, world=None):
        return _to_beam(np.zeros_like(beams), beams)


class Heuristic:
    """Decentralized and hand-written, on each jammer's own particle-filter beliefs.

    If the believed bearings of all adversaries fit inside one beam, cover them all (aim at the
    middle of their span). Otherwise jammer w covers adversary w mod M - a convention fixed in
    advance, not communication: no jammer learns anything about another at run time.
    """

    def __init__(self, cfg: ScenarioConfig, num_envs: int):
        self.cfg, self.E, self.W, self.M = cfg, num_envs, cfg.num_jammers, cfg.num_adversaries
        self.filters = BatchedParticleFilter(self.E * self.W, self.M, cfg.filter, cfg.sensing.bearing_noise_std)
        self.width = 2 * cfg.beam.half_width

    def reset(self, seeds):
        self.filters.reset([BatchedParticleFilter.owner_stream(int(s), w) for s in np.broadcast_to(seeds, (self.E,))
                            for w in range(self.W)])

    def believed_bearings(self, bearings) -> np.ndarray:
        """One step of every jammer's filters: the believed bearings (E, W, M), wrapped."""
        mean, _ = self.filters.step(np.asarray(bearings).reshape(self.E * self.W, self.M))
        return wrap(mean).reshape(self.E, self.W, self.M)

    def decide(self, bearings, beams, world=None):
        mean = self.believed_bearings(bearings)
        lo, hi = mean.min(axis=-1), mean.max(axis=-1)
        span_ok = (hi - lo) <= self.width * 0.9
        own = mean[:, np.arange(self.W), np.arange(self.W) % self.M]
        target = np.where(span_ok, 0.5 * (lo + hi), own)
        return _to_beam(target, beams)


class HeuristicUnowned(Heuristic):
    """The heuristic, and with more adversaries than jammers also the adversaries nobody owns.

    When all believed bearings fit in one beam it covers them all, as the heuristic does. Otherwise
    jammer w covers its own adversary w mod M together with as many of the adversaries no jammer
    owns (m >= W) as fit in the beam with it, aiming at the middle of their span; of equally many,
    the narrowest span. With M <= W nobody's adversary is unowned and it is the heuristic exactly.
    Still decentralized: its own beliefs, its index, and a convention fixed in advance.
    """

    def __init__(self, cfg: ScenarioConfig, num_envs: int):
        super().__init__(cfg, num_envs)
        unowned = np.arange(self.W, self.M)
        # every subset of the unowned adversaries, as rows of a mask (M - W is small: 2v4 has 4 rows)
        self.subsets = np.array([[(k >> i) & 1 for i in range(unowned.size)] for k in range(2 ** unowned.size)],
                                dtype=bool).reshape(2 ** unowned.size, unowned.size)
        self.unowned = unowned

    def decide(self, bearings, beams, world=None):
        mean = self.believed_bearings(bearings)
        lo, hi = mean.min(axis=-1), mean.max(axis=-1)
        fit = self.width * 0.9
        own = mean[:, np.arange(self.W), np.arange(self.W) % self.M]
        # the unowned adversaries' bearings relative to the own one, and each subset's span with it
        rel = wrap(mean[..., self.unowned] - own[..., None])  # (E, W, U)
        inside = self.subsets[None, None]  # (1, 1, S, U)
        low = np.where(inside, rel[:, :, None], 0.0).min(-1, initial=0.0)  # (E, W, S); the own one is at 0
        high = np.where(inside, rel[:, :, None], 0.0).max(-1, initial=0.0)
        size = np.where(high - low <= fit, self.subsets.sum(-1), -1)  # subsets that do not fit: never chosen
        best = np.lexsort((high - low, -size), axis=-1)[..., 0]  # most adversaries, then narrowest
        pick = np.take_along_axis(low + high, best[..., None], -1)[..., 0]
        target = np.where((hi - lo) <= fit, 0.5 * (lo + hi), own + 0.5 * pick)
        return _to_beam(wrap(target), beams)


class Oracle:
    """CENTRALIZED upper bound: true positions, extrapolated one step straight ahead, and a joint
    search over candidate beams (at each adversary, and at the middle of each pair that fits)."""

    centralized = True  # decide() reads the world's true state

    def __init__(self, cfg: ScenarioConfig, num_envs: int):
        self.cfg, self.E, self.W, self.M = cfg, num_envs, cfg.num_jammers, cfg.num_adversaries
        self.hw = cfg.beam.half_width

    def reset(self, seeds):
        pass

    def decide(self, bearings, beams, world=None):
        if world is None:
            raise ValueError("the oracle needs the world (it is centralized)")
        from jam_sim.world import _true_bearings
        w_ = world
        step = self.cfg.world.step_length
        nxt = w_.pos + step * np.stack([np.cos(w_.heading), np.sin(w_.heading)], axis=-1)
        nxt = np.clip(nxt, 0, self.cfg.world.region_size)
        g = w_.geometry
        tb = np.empty((self.E, self.W, self.M))
        _true_bearings(nxt, g.positions, g.facings, g.signs, tb)
        target = np.zeros((self.E, self.W))
        for e in range(self.E):
            cands = []
            for w in range(self.W):
                c = [b for b in tb[e, w] if abs(b) <= BEAM_LIMIT + self.hw]
                for i in range(self.M):
                    for j in range(i + 1, self.M):
                        if abs(wrap(tb[e, w, i] - tb[e, w, j])) <= 2 * self.hw:
                            c.append(float(wrap(tb[e, w, j] + 0.5 * wrap(tb[e, w, i] - tb[e, w, j]))))
                cands.append(np.clip(np.array(c or [0.0]), -BEAM_LIMIT, BEAM_LIMIT))
            best, best_k = None, -1
            for combo in np.array(np.meshgrid(*cands)).reshape(self.W, -1).T:
                covered = (np.abs(wrap(tb[e] - combo[:, None])) <= self.hw).any(axis=0).sum()
                if covered > best_k:
                    best, best_k = combo, covered
            target[e] = best
        return _to_beam(target, beams)


BASELINES = {"random": RandomBeam, "fixed": FixedBeam, "heuristic": Heuristic, "heuristic_unowned": HeuristicUnowned,
             "oracle": Oracle}


def make_baseline(name: str, cfg: ScenarioConfig, num_envs: int):
    """The baseline controller ``name`` for ``num_envs`` environments."""
    return BASELINES[name](cfg, num_envs)
