"""The actor's input, built in one place: each owner's filters -> encoded beliefs -> actor input.

The trainer (through JammerTeam), the live agent and the PettingZoo / TorchRL envs all build
observations with ``ObservationBuilder``, so an env user's observation is exactly what the
project's own MAPPO trains on for the same configuration.
"""
from __future__ import annotations

import math
from typing import Literal, NamedTuple, Optional, Sequence

import numpy as np

from jam_sim.angles import BEAM_LIMIT, TWO_PI, wrap
from jam_sim.config import ScenarioConfig

from .encoding import encode, input_dim
from .particle_filter import BatchedParticleFilter

Observation = Literal["belief", "raw"]


class InputFormat(NamedTuple):
    """Everything that decides how an actor's input is built from the filters."""

    encoding: str
    index_size: int  # one-hot jammer index entries (0 = no index)
    adversary_order: str  # "fixed", "own_first" or "own_then_unowned" (adversary_order_of)
    belief_velocity: bool
    process_noise_std: Optional[float]  # the filters' p_p (None: the scenario's)

    @classmethod
    def from_config(cls, cfg: ScenarioConfig) -> "InputFormat":
        """The format a policy trained on ``cfg`` reads."""
        return cls(cfg.filter.encoding, cfg.num_jammers if cfg.policy.jammer_index else 0,
                   cfg.policy.adversary_order, cfg.policy.belief_velocity, cfg.filter.process_noise_std)


def adversary_order_of(order: str, jammer: int, num_jammers: int, num_adversaries: int) -> list[int]:
    """The adversaries in the order jammer ``jammer`` lists them - conventions fixed in advance, as the
    heuristic's, so no jammer learns anything about another at run time.

    fixed: index order. own_first: its own adversary (jammer mod M) first, then cyclic order.
    own_then_unowned: its own first, then the adversaries no jammer owns, then the other jammers' own
    (index order) - so with more adversaries than jammers, the ones nobody tracks by convention sit in
    the same input slots for every jammer. For 2 jammers and 2 adversaries the last two agree.
    """
    M, own = num_adversaries, jammer % num_adversaries
    if order == "fixed":
        return list(range(M))
    if order == "own_first":
        return [(own + i) % M for i in range(M)]
    if order == "own_then_unowned":
        owned = sorted({w % M for w in range(num_jammers)})
        return [own] + [a for a in range(M) if a not in owned] + [a for a in owned if a != own]
    raise ValueError(f"unknown adversary order '{order}'")


def observation_dim(encoding: str, num_adversaries: int, observation: Observation = "belief",
                    index_size: int = 0, belief_velocity: bool = False) -> int:
    """belief: [phi, encoded belief per adversary, (belief mean change per adversary)]; raw (no
    particle filter): [phi, bearings]; then the one-hot jammer index (index_size entries, 0 = none)."""
    base = input_dim(encoding, num_adversaries) if observation == "belief" else 1 + num_adversaries
    velocity = num_adversaries if belief_velocity and observation == "belief" else 0
    return base + velocity + int(index_size)


def observation_bounds(fmt: InputFormat, num_adversaries: int, observation: Observation,
                       bearing_limit: float) -> tuple[np.ndarray, np.ndarray]:
    """Elementwise (low, high) of the input: the tight box an env declares.

    beam phi in [-pi/2, pi/2]; a circular variance in [0, 1]; a belief mean in [0, 2pi) (paper),
    (-pi, pi] (wrapped, relative), or a cos/sin in [-1, 1]; a raw bearing within the sensor's
    field of view (``bearing_limit``, or 0 for a missing one); a belief change in [-pi, pi];
    a one-hot entry in [0, 1].
    """
    M = num_adversaries
    lo, hi = [-BEAM_LIMIT], [BEAM_LIMIT]
    if observation == "raw":
        lo += [-bearing_limit] * M
        hi += [bearing_limit] * M
    else:
        per = {"paper": ([0.0, 0.0], [TWO_PI, 1.0]), "wrapped": ([-math.pi, 0.0], [math.pi, 1.0]),
               "relative": ([-math.pi, 0.0], [math.pi, 1.0]), "cossin": ([-1.0, -1.0, 0.0], [1.0, 1.0, 1.0])}
        plo, phi = per[fmt.encoding]
        lo += plo * M
        hi += phi * M
        if fmt.belief_velocity:
            lo += [-math.pi] * M
            hi += [math.pi] * M
    lo += [0.0] * fmt.index_size
    hi += [1.0] * fmt.index_size
    return np.array(lo, np.float32), np.array(hi, np.float32)


class ObservationBuilder:
    """Filters and input encoding of jammers ``jammer_ids`` in E environments; owner (e, w) uses only
    its own bearings and beam. ``observation="raw"`` runs no filter (the no-particle-filter baseline)."""

    def __init__(self, cfg: ScenarioConfig, fmt: InputFormat, num_envs: int = 1,
                 jammer_ids: Optional[Sequence[int]] = None, observation: Observation = "belief",
                 parallel_filters: bool = False):
        self.cfg = cfg
        self.E = int(num_envs)
        self.jammer_ids = list(range(cfg.num_jammers)) if jammer_ids is None else [int(j) for j in jammer_ids]
        self.W, self.M = len(self.jammer_ids), cfg.num_adversaries
        self.observation = observation
        self.filters = BatchedParticleFilter(self.E * self.W, self.M, cfg.filter, cfg.sensing.bearing_noise_std,
                                             parallel=parallel_filters)
        self._prev_mean = None  # each owner's belief means of the last step (belief_velocity)
        self.set_format(fmt)

    def set_format(self, fmt: InputFormat) -> None:
        if fmt.index_size and max(self.jammer_ids) >= fmt.index_size:
            raise ValueError(f"the actor knows {fmt.index_size} jammer indices; jammer {max(self.jammer_ids)} "
                             "is beyond them")
        self.format = fmt
        # the filters predict with the p_p the policy was trained with (a swap changes it between steps)
        self.filters.process_noise_std = (self.cfg.filter.process_noise_std if fmt.process_noise_std is None
                                          else fmt.process_noise_std)
        # per owner jammer, the adversary order of its input
        self._order = None if fmt.adversary_order == "fixed" else \
            np.array([adversary_order_of(fmt.adversary_order, j, self.cfg.num_jammers, self.M) for j in self.jammer_ids])
        self._owner_rows = np.arange(self.W)[:, None]  # with _order: a gather, per owner jammer
        self.dim = observation_dim(fmt.encoding, self.M, self.observation, fmt.index_size, fmt.belief_velocity)

    def reset(self, seeds) -> None:
        """Per-environment seeds (E,): owner (e, w) takes jammer w's filter stream of seed e."""
        seeds = np.broadcast_to(np.asarray(seeds, dtype=np.int64), (self.E,))
        self.filters.reset(np.array([BatchedParticleFilter.owner_stream(int(s), w) for s in seeds
                                     for w in self.jammer_ids], dtype=np.uint64))
        self._prev_mean = None  # no belief before the first step: its change reads 0

    def __call__(self, bearings: np.ndarray, beams: np.ndarray) -> np.ndarray:
        """Each owner's input (E, W, D) float32 from its own bearings (E, W, M) and beam (E, W)."""
        E, W, M = self.E, self.W, self.M
        fmt = self.format
        if self.observation == "raw":
            # the no-particle-filter baseline still runs no filter: NaN (missing) bearings become 0
            b = self._reorder(np.nan_to_num(np.asarray(bearings, dtype=np.float64).reshape(E, W, M)))
            x = np.concatenate([np.asarray(beams).reshape(E, W, 1), b], axis=-1).astype(np.float32)
        else:
            mean, var = self.filters.step(np.asarray(bearings).reshape(E * W, M))
            change = None
            if fmt.belief_velocity:
                change = np.zeros_like(mean) if self._prev_mean is None else wrap(mean - self._prev_mean)
                self._prev_mean = mean
                change = self._reorder(change.reshape(E, W, M)).astype(np.float32)
            mean, var = (self._reorder(v.reshape(E, W, M)).reshape(E * W, M) for v in (mean, var))
            x = encode(np.asarray(beams).reshape(E * W), mean, var, fmt.encoding).reshape(E, W, -1)
            if change is not None:
                x = np.concatenate([x, change], axis=-1)
        if fmt.index_size:
            onehot = np.zeros((E, W, fmt.index_size), np.float32)
            onehot[:, np.arange(W), self.jammer_ids] = 1.0
            x = np.concatenate([x, onehot], axis=-1)
        return x

    def _reorder(self, per_adversary: np.ndarray) -> np.ndarray:
        """(E, W, M) in index order -> each jammer's own order."""
        if self._order is None:
            return per_adversary
        return per_adversary[:, self._owner_rows, self._order]
