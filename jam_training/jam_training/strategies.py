"""The one strategy registry: every strategy that `jam train`, `jam eval`, `jam sweep`, `jam ablate`
and `jam report` know, as a small frozen record of named facts.

It is a plain data module at the root of jam_training and imports nothing of jam_training: the
learning side (which trainer and observation a training strategy uses) and the evaluation side
(deterministic acting, which runs a strategy's policies come from, labels, centralized or not) both
read it, and neither has to import the other - learning must not import evaluation, and evaluation
and experiments must not own a second copy of these facts. The controllers themselves live where
they run: trained strategies act through jam_agent.team.JammerTeam, baselines are
jam_agent.baselines (tests/test_structure.py checks that both lists agree).

Trained (decentralized): mappo, mappo_det (the mean action of a MAPPO policy), ippo, nopf.
Baselines: random (beam uniform in the front half-plane each step), fixed (beam straight ahead),
heuristic (hand-written, decentralized), heuristic_unowned (the heuristic, also covering the
adversaries no jammer owns where they fit with its own), and oracle - CENTRALIZED: it sees the true positions of
every adversary and sets all beams jointly; an upper bound, not a decentralized strategy.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

TRAINERS = ("mappo", "ippo")  # learner modes (jam_training.learning.mappo.Learner)
OBSERVATIONS = ("belief", "raw")  # actor inputs: particle-filter beliefs, or the raw bearings


@dataclass(frozen=True)
class Strategy:
    name: str  # what --strategy takes; "strategy" in eval.json
    label: str  # its row in tables and figures
    trainer: Optional[str] = None  # learner mode that trains it ("mappo" | "ippo"); None: a baseline
    observation: str = "belief"  # actor input of a trained strategy ("belief" | "raw")
    deterministic: bool = False  # acts with the policy mean instead of sampling
    centralized: bool = False  # sees the true world state: an upper bound, not a decentralized strategy
    trained_as: Optional[str] = None  # the training strategy whose runs it acts with (None: its own)

    def __post_init__(self):
        if self.trainer not in (None, *TRAINERS):
            raise ValueError(f"{self.name}: trainer {self.trainer!r} is not one of {TRAINERS}")
        if self.observation not in OBSERVATIONS:
            raise ValueError(f"{self.name}: observation {self.observation!r} is not one of {OBSERVATIONS}")
        if self.trainer is None and (self.deterministic or self.trained_as):
            raise ValueError(f"{self.name}: a baseline is neither trained nor acts with a trained policy")

    @property
    def trained(self) -> bool:
        """Acts with trained policies (else: a baseline controller)."""
        return self.trainer is not None

    @property
    def run_name(self) -> str:
        """The training strategy that makes its policies (`jam train --strategy`, the checkpoints'
        "strategy"): mappo_det acts with mappo's runs. A baseline: its own name."""
        return self.trained_as or self.name

    @property
    def trainable(self) -> bool:
        """A training strategy of its own (`jam train --strategy` takes it)."""
        return self.trained and self.run_name == self.name

    def dir_name(self, recipe: str = "paper") -> str:
        """results/runs/<key>/<this>/: the training run (or the baseline), suffixed by its recipe
        unless it is the paper's."""
        return self.run_name if recipe == "paper" else f"{self.run_name}_{recipe}"


STRATEGIES: dict[str, Strategy] = {s.name: s for s in (
    Strategy("mappo", "MAPPO (stochastic)", trainer="mappo"),
    Strategy("mappo_det", "MAPPO (deterministic)", trainer="mappo", deterministic=True, trained_as="mappo"),
    Strategy("ippo", "IPPO", trainer="ippo"),
    Strategy("nopf", "MAPPO without particle filter", trainer="mappo", observation="raw"),
    Strategy("random", "random beam"),
    Strategy("fixed", "fixed beam"),
    Strategy("heuristic", "decentralized heuristic"),
    Strategy("heuristic_unowned", "decentralized heuristic + the unowned adversaries that fit"),
    Strategy("oracle", "centralized oracle (not decentralized)", centralized=True),
)}
ALL_STRATEGIES = tuple(STRATEGIES)
TRAINED = tuple(n for n, s in STRATEGIES.items() if s.trained)  # act with trained policies
TRAINING_STRATEGIES = tuple(n for n, s in STRATEGIES.items() if s.trainable)  # jam train --strategy
BASELINES = tuple(n for n, s in STRATEGIES.items() if not s.trained)


def get_strategy(name: str) -> Strategy:
    """The registered strategy ``name``; ValueError naming the choices otherwise."""
    try:
        return STRATEGIES[name]
    except KeyError:
        raise ValueError(f"unknown strategy '{name}'; choose from {', '.join(ALL_STRATEGIES)}") from None


def training_strategy(name: str) -> Strategy:
    """The training strategy ``name`` (mappo, ippo, nopf); ValueError for any other name."""
    s = STRATEGIES.get(name)
    if s is None or not s.trainable:
        raise ValueError(f"strategy '{name}' is not trained; trained strategies: {sorted(TRAINING_STRATEGIES)}")
    return s
