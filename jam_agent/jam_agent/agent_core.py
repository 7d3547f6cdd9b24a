"""The agent's ROS-free logic: episode tracking, input checks, decisions, counters, policy swaps.
``jam_agent.agent_node`` only turns messages into calls of this class."""
from __future__ import annotations

import math
from collections import deque
from typing import Optional

import numpy as np

from jam_sim.angles import BEARING_LIMIT
from jam_sim.config import ConfigError, ScenarioConfig

from .acting import apply_action
from .checkpoint import CheckpointError, load_acting_policy, training_mismatches, untrained_version
from .team import JammerTeam, make_actor

LATENCY_WINDOW = 10_000  # decisions kept for the latency percentiles: memory stays bounded in long runs
# How far one Bearings may move the agent's episode forward within a run (a new run id starts the
# count afresh): a message that claims more (a corrupt or hostile one, e.g. episode 2**32-1) would
# otherwise silence the agent for good.
MAX_EPISODE_ADVANCE = 1000
HOLD = "hold"  # a staged policy waits for a commit
# A Bearings of another run while the current one is under way (its last message less than this,
# or 3 of its own intervals, ago) comes from a second simulator on the domain: refused, counted,
# so that the run under way keeps its agents. A restarted simulator starts seconds after the end of
# the last run (process start and its settle wait), and is followed at once.
RUN_SILENCE_S = 1.0
# how an agent acts: as the policy file recommends (None), sampling (False), with the mean (True)
ACTION_MODES = {"auto": None, "stochastic": False, "deterministic": True}


class AgentCore:
    """The ROS-free part: episode tracking, input checks, decisions, counters, policy swaps."""

    def __init__(self, cfg: ScenarioConfig, jammer: int, seed: int, deterministic: Optional[bool] = None,
                 policy_seed: int = 0):
        """``deterministic`` None: act in the mode the policy file recommends (its ``acting_mode``:
        the mode it jams best in; stochastic for files without one)."""
        if not 0 <= jammer < cfg.num_jammers:
            raise ConfigError(f"jammer index {jammer} outside the scenario's {cfg.num_jammers} jammers")
        self.cfg = cfg
        self.jammer = int(jammer)
        self.name = f"jammer_{jammer}"
        self.seed = int(seed)
        # acting with a policy file needs no torch: the untrained actor (torch's initialisation, as
        # in-process) is made only if the agent acts before any policy is loaded
        self.actor = None
        self.policy_seed = int(policy_seed)
        self.version = untrained_version(policy_seed)
        self.fixed_mode = deterministic
        self._team: Optional[JammerTeam] = None
        self.pending = None  # (actor, version, acting mode) to take over at a step boundary
        self.pending_at = None  # None: the next step; HOLD: a commit will say; (run, episode, step): then
        self.committed_took_over = False  # the last committed policy acts already: too late to cancel it
        self.last_commit = None  # (run, episode, step) of the last commit accepted: jam swap may resend it
        self.run_id = None  # the simulator run being answered; episode and step count within it
        self._last_arrival = None  # when the current run's last Bearings came (time.monotonic(), the node's)
        self._interval = 0.0  # the current run's typical time between Bearings (a running mean)
        self.episode = None
        self.last_step = -1
        # noise_std_mismatch: Bearings whose stated p_m differs from this agent's configuration (its
        # filters use its own p_m; a different one means simulator and agent disagree on the scenario)
        self.counters = {"received": 0, "runs": 0, "decisions": 0, "missing_bearings": 0, "swaps": 0,
                         "noise_std_mismatch": 0, "foreign_publishers": 0}
        self.rejected: dict[str, int] = {}
        self.last_rejection = ""  # why decide() returned None last
        # where this scenario differs from the training scenario of the policy loaded last (its
        # fields that change what the actor sees or the world's motion), "field: trained X, now Y"
        # each; empty for the untrained actor and for a policy used as trained
        self.training_mismatches: list[str] = []
        self.latencies_ns: deque[int] = deque(maxlen=LATENCY_WINDOW)  # the newest decisions only

    def load(self, path: str, immediate: bool = False, hold: bool = False) -> str:
        """Validate a checkpoint; it becomes active at the next step (or now; or, held, at the step a
        commit names: jam swap's staging). Raises CheckpointError. Sets ``training_mismatches``."""
        if isinstance(self.pending_at, tuple):  # committed for a step not reached yet: it stays
            raise CheckpointError(f"a committed swap is pending for episode {self.pending_at[1]} step "
                                  f"{self.pending_at[2]}; load again once it has taken over")
        ckpt = load_acting_policy(path, self.cfg)
        self.training_mismatches = [str(m) for m in training_mismatches(ckpt.metadata, self.cfg, path)]
        self.committed_took_over = False
        if immediate:
            self._activate(ckpt.actor, ckpt.version, ckpt.acting_mode)
        else:
            self.pending = (ckpt.actor, ckpt.version, ckpt.acting_mode)
            self.pending_at = HOLD if hold else None
        return ckpt.version

    def position(self) -> tuple[int, int, int]:
        """(run id, episode, last step acted on): 0, 0, -1 before the first step."""
        return self.run_id or 0, self.episode if self.episode is not None else 0, self.last_step

    def commit(self, run_id: int, episode: int, step: int) -> Optional[str]:
        """The held policy takes over at the first step at or after (episode, step) of run ``run_id``,
        or at the first step of another run. A step at or past the episode's end counts on into the
        next episodes (jam swap adds its margin without knowing the episode length; read as "the next
        episode's first step" it would come at once for one agent and be passed for the other).
        None, or why not (nothing held, or already passed). The commit accepted last, once more, is
        accepted again, pending or taken over: jam swap resends a request it had no answer to."""
        episode, step = episode + step // self.cfg.world.episode_steps, step % self.cfg.world.episode_steps
        if (run_id, episode, step) == self.last_commit and (self.pending_at == self.last_commit
                                                            or self.committed_took_over):
            return None
        if self.pending is None or self.pending_at != HOLD:
            return "no policy staged"
        if self.run_id == run_id and self.episode is not None and (self.episode, self.last_step) >= (episode, step):
            return f"step {run_id:#x}/{episode}/{step} already passed (at {self.episode}/{self.last_step})"
        self.pending_at, self.committed_took_over = (run_id, episode, step), False
        self.last_commit = self.pending_at
        return None

    def cancel(self) -> bool:
        """Drop a staged or committed policy (jam swap's roll-back). False when the committed one
        acts already: the cancel came too late."""
        if self.pending_at is not None:
            self.pending, self.pending_at = None, None
            return True
        return not self.committed_took_over

    def _swap_due(self, obs) -> bool:
        at = self.pending_at
        if at is None or at == HOLD:
            return at is None
        return obs.run_id != at[0] or (obs.episode, obs.step) >= (at[1], at[2])

    @property
    def team(self) -> JammerTeam:
        if self._team is None:  # no policy loaded yet: the untrained seeded actor
            self.actor = make_actor(self.cfg, self.policy_seed)
            self._team = JammerTeam(self.cfg, self.actor, 1, jammer_ids=[self.jammer],
                                    deterministic=bool(self.fixed_mode))
        return self._team

    @property
    def deterministic(self) -> bool:
        return self.team.deterministic

    def _activate(self, actor, version: str, acting_mode: str = "stochastic") -> None:
        self.actor, self.version = actor, version
        deterministic = acting_mode == "deterministic" if self.fixed_mode is None else self.fixed_mode
        if self._team is None:
            self._team = JammerTeam(self.cfg, actor, 1, jammer_ids=[self.jammer], deterministic=deterministic)
        else:
            self._team.deterministic = deterministic
            self._team.set_actor(actor)

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.last_rejection = reason

    def _refuse(self, reason: str) -> None:
        self.reject(reason)
        return None

    def _another_run_under_way(self, run_id: int, now_s: Optional[float]) -> bool:
        """``run_id`` is not the run being answered, and that one still sends (see RUN_SILENCE_S)."""
        if now_s is None or self.run_id is None or run_id == self.run_id or self._last_arrival is None:
            return False
        return now_s - self._last_arrival < max(RUN_SILENCE_S, 3.0 * self._interval)

    def _arrived(self, now_s: Optional[float]) -> None:
        if now_s is not None:
            if self._last_arrival is not None:
                gap = now_s - self._last_arrival
                self._interval = gap if self._interval == 0.0 else self._interval + 0.1 * (gap - self._interval)
            self._last_arrival = now_s

    def decide(self, obs, now_s: Optional[float] = None):
        """An Observation -> (delta, new beam angle, Decision) or None when the input is rejected
        (``last_rejection`` says why). ``now_s``: when it arrived (a live agent's monotonic clock),
        for the rule on a second run under way; None (in-process): every new run is followed."""
        self.counters["received"] += 1
        bearings = np.asarray(obs.bearings)
        if bearings.shape != (self.cfg.num_adversaries,) or (np.abs(bearings) > BEARING_LIMIT).any():
            return self._refuse("malformed bearings")  # before any state changes (the codec checks it too)
        if self._another_run_under_way(obs.run_id, now_s):
            return self._refuse("another run while one is under way")
        if obs.run_id != self.run_id:  # a new simulator run: its episode numbers start afresh
            self.run_id, self.episode, self.last_step = obs.run_id, None, -1
            self._last_arrival, self._interval = None, 0.0
            self.counters["runs"] += 1
        self._arrived(now_s)
        if not 0 <= obs.step < self.cfg.world.episode_steps:
            return self._refuse("step out of range")  # adopting it would drop the rest of the episode as stale
        if self.episode is not None and obs.episode > self.episode + MAX_EPISODE_ADVANCE:
            return self._refuse("episode out of range")
        if self.episode is not None and obs.episode < self.episode:
            return self._refuse("stale episode")
        if obs.episode == self.episode and obs.step <= self.last_step:
            return self._refuse("stale or out-of-order step")
        if obs.episode != self.episode:
            if obs.step != 0:
                # joined mid-episode: act anyway, but the streams cannot match a full run
                self.reject("episode joined mid-way")
            self.episode = obs.episode
            self.team.reset([self.seed + obs.episode])
        elif obs.step != self.last_step + 1:
            self.reject("skipped steps")
        if self.pending is not None and self._swap_due(obs):  # the swap happens here, between two steps
            self.committed_took_over = isinstance(self.pending_at, tuple)
            self._activate(*self.pending)
            self.pending, self.pending_at = None, None
            self.counters["swaps"] += 1
        self.last_step = obs.step
        if not math.isclose(obs.noise_std, self.cfg.sensing.bearing_noise_std, rel_tol=1e-6, abs_tol=1e-12):
            self.counters["noise_std_mismatch"] += 1
        if np.isnan(obs.bearings).any():
            self.counters["missing_bearings"] += int(np.isnan(obs.bearings).sum())
        d = self.team.decide(obs.bearings.reshape(1, 1, -1), np.array([[obs.beam_angle]]))
        self.counters["decisions"] += 1
        delta = float(d.actions[0, 0])
        beam = float(apply_action(obs.beam_angle, delta, self.cfg.beam.max_slew))  # what the simulator will do
        return delta, beam, d

    def warm_up(self) -> None:
        """Compile the numba kernels before the first real bearings arrive (a fresh cache takes
        seconds, longer than a lockstep command timeout); leaves no trace in the streams. Call it
        once the policy is loaded: before, it makes the untrained actor (and imports torch)."""
        acting = self.team.runners[0].actor  # frozen, as the team acts with it
        scratch = JammerTeam(self.cfg, acting, 1, jammer_ids=[self.jammer])
        scratch.reset([0])
        scratch.decide(np.zeros((1, 1, self.cfg.num_adversaries)), np.zeros((1, 1)))

    def stats(self) -> dict:
        lat = np.array(self.latencies_ns, dtype=np.float64) / 1e6
        return {"agent": self.name, "policy_version": self.version, **self.counters, "rejected": dict(self.rejected),
                "latency_ms": {"p50": float(np.percentile(lat, 50)) if lat.size else None,
                               "p99": float(np.percentile(lat, 99)) if lat.size else None,
                               "max": float(lat.max()) if lat.size else None, "n": int(lat.size),
                               "window": LATENCY_WINDOW}}
