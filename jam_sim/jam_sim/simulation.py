"""The simulator's ROS-free logic: one world, episode bookkeeping, the lockstep / realtime command
rules, metrics. ``jam_sim.simulator_node`` only turns messages into calls of this class."""
from __future__ import annotations

import dataclasses
import math
import secrets

import numpy as np

from .config import ScenarioConfig
from .metrics import JamMetrics
from .world import BatchedWorld


SETTLE_S = 1.0  # after matching: the reverse discovery direction (agent -> us), and any other simulator, settle
SETTLE_TICK_S = 0.5  # while settling, the graph's nodes are compared this often
SETTLE_MAX_EXTRA_S = 3.0  # how much longer than SETTLE_S nodes still appearing may keep it settling


def settled(elapsed_s: float, nodes_changed: bool) -> bool:
    """Whether the wait after matching is over: SETTLE_S at least, longer while the graph still shows
    new nodes (discovery under way: another system on the domain, whose simulator this one must see
    before it sends a step, is found node by node), but at most SETTLE_MAX_EXTRA_S longer."""
    return elapsed_s >= SETTLE_S and (not nodes_changed or elapsed_s >= SETTLE_S + SETTLE_MAX_EXTRA_S)


def new_run_id() -> int:
    """A random, nonzero 63-bit run id (it fits a ROS integer parameter and the messages' uint64)."""
    return secrets.randbits(63) or 1


class SimulatorCore:
    """The ROS-free part of the node: world, episode bookkeeping, command matching, metrics."""

    def __init__(self, cfg: ScenarioConfig, seed: int, dt_ns: int, run_id: int = 0):
        """``run_id`` 0: draw a random one. It is not derived from the seed: a restarted simulator
        with the same seed is another run, whose episodes must not be mixed with the first's."""
        self.cfg = cfg
        self.seed = int(seed)
        self.run_id = int(run_id) or new_run_id()
        self.dt_ns = int(dt_ns)
        self.world = BatchedWorld(cfg, 1)
        self.metrics = JamMetrics(cfg.num_adversaries)
        self.episode = -1
        self.step = 0
        self.global_step = 0
        self.bearings = None
        self.episode_reward = 0.0
        self.missed = np.zeros(cfg.num_jammers, dtype=np.int64)
        self.rejected: dict[str, int] = {}
        self.commands_applied = 0  # in this run: none yet while another simulator's agents refuse our steps
        self.commands: list[dict] = [dict() for _ in range(cfg.num_jammers)]  # per jammer: step -> command

    def stamp_ns(self) -> int:
        return self.global_step * self.dt_ns

    def start_episode(self, episode: int) -> int:
        self.episode = int(episode)
        self.step = 0
        self.episode_reward = 0.0
        seed = self.seed + self.episode
        self.bearings = self.world.reset([seed])
        for c in self.commands:
            c.clear()
        return seed

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def advance(self, deltas: np.ndarray):
        res = self.world.step(np.asarray(deltas, dtype=np.float64).reshape(1, -1))
        self.metrics.add_step(res.jammed_any, res.rewards)
        self.episode_reward += float(res.rewards.sum())
        self.bearings = res.bearings
        return res

    def end_episode(self) -> None:
        self.metrics.end_episodes([self.episode_reward])

    # -- the lockstep / realtime rules, ROS-free (the node only feeds messages in) --------------
    def begin_step(self, step: int) -> None:
        self.step = int(step)

    def offer_command(self, jammer: int, cmd, mode: str) -> bool:
        """Keep a decoded BeamCommand for jammer ``jammer``, or count why it is refused."""
        # lockstep: a command for a step already taken is stale; realtime: the newest counts
        if cmd.run_id != self.run_id:  # an agent still answering another simulator's run
            self.reject("another run")
            return False
        if cmd.episode != self.episode or (mode == "lockstep" and cmd.step < self.step):
            self.reject("stale")
            return False
        if not math.isfinite(cmd.delta):
            # counted, and the beam holds at once: waiting for the timeout would stall lockstep
            self.reject("non-finite delta")
            cmd = dataclasses.replace(cmd, delta=0.0, beam_angle=math.nan)
        self.commands[jammer][cmd.step] = cmd
        return True

    def step_complete(self) -> bool:
        """Lockstep: every jammer's command for the current step is in."""
        return all(self.step in c for c in self.commands)

    def take_deltas(self, mode: str) -> np.ndarray:
        """The beam changes to apply now; a jammer without a command holds its beam (a miss, counted)."""
        deltas = np.zeros(self.cfg.num_jammers)
        for w, cmds in enumerate(self.commands):
            if mode == "lockstep":
                c = cmds.pop(self.step, None)
            else:  # the newest command not yet applied
                c = cmds[max(cmds)] if cmds else None
                cmds.clear()
            if c is None:
                self.missed[w] += 1
            else:
                deltas[w] = c.delta
                self.commands_applied += 1
            for old in [s for s in cmds if s <= self.step]:  # late commands can no longer apply
                cmds.pop(old)
        return deltas

    def summary(self) -> dict:
        return {**self.metrics.summary(), "missed_commands": [int(m) for m in self.missed],
                "rejected_commands": dict(self.rejected), "scenario": self.cfg.name, "seed": self.seed,
                "run_id": self.run_id}


