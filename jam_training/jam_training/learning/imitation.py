"""Imitation warm start (training.imitation_teacher): before PPO, the actor regresses onto a teacher's
actions, on the inputs the actor itself would see.

The teacher is a baseline controller acting in the world; the student's own filters run beside it on
the same bearings, so each sample is (what this jammer's actor would see, what the teacher did). The
teacher may be privileged (the oracle sees true positions): only the student acts at run time, so
execution stays decentralized. PPO then starts from the fitted mean with the recipe's initial std,
and from a fresh optimizer state.
"""
from __future__ import annotations

import numpy as np
import torch

from jam_agent.baselines import make_baseline
from jam_agent.team import Decision, JammerTeam
from jam_sim.config import ScenarioConfig

from .mappo import Learner
from .rollouts import collect, training_seed

TEACHER_EPISODE_OFFSET = 900_000  # training-seed slots of teacher episodes: disjoint from PPO's (< 900,000)
MINIBATCH = 256
LEARNING_RATE = 1e-3


class TeacherLabelled:
    """A controller for run_episode_batch: the teacher acts; the student's inputs are recorded."""

    def __init__(self, student: JammerTeam, teacher):
        self.student, self.teacher = student, teacher

    def reset(self, seeds) -> None:
        self.student.reset(seeds)
        self.teacher.reset(seeds)

    def decide(self, bearings, beams, world=None) -> Decision:
        x = self.student.inputs(bearings, beams)  # steps the student's own filters
        a = np.asarray(self.teacher.decide(bearings, beams, world).actions, dtype=np.float64)
        zeros = np.zeros_like(a)
        return Decision(x, a, zeros, a, zeros)


def _fit(actor, x: torch.Tensor, target: torch.Tensor, epochs: int, generator: torch.Generator) -> float:
    """Mean squared error of the actor's mean against the teacher's action, minibatch Adam; the last
    epoch's mean loss."""
    params = [p for name, p in actor.named_parameters() if name != "log_std"]  # the std stays the recipe's
    opt = torch.optim.Adam(params, lr=LEARNING_RATE)
    loss_sum, n = 0.0, 0
    for _ in range(epochs):
        perm = torch.randperm(x.shape[0], generator=generator)
        loss_sum, n = 0.0, 0
        for start in range(0, x.shape[0], MINIBATCH):
            idx = perm[start:start + MINIBATCH]
            loss = (actor(x[idx])[0] - target[idx]).pow(2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            loss_sum, n = loss_sum + loss.item() * idx.numel(), n + idx.numel()
    return loss_sum / max(n, 1)


def imitation_warm_start(learner: Learner, cfg: ScenarioConfig, run_seed: int, observation: str) -> dict:
    """Fit the learner's actor(s) to ``cfg.training.imitation_teacher`` on imitation_episodes episodes
    (environment seeds training_seed(run_seed, TEACHER_EPISODE_OFFSET + k)). Deterministic under the
    seed. Returns what the teacher jammed and the fit's final error."""
    tcfg = cfg.training
    n = tcfg.imitation_episodes
    student = JammerTeam(cfg, learner.acting(), n, observation=observation)
    teacher = make_baseline(tcfg.imitation_teacher, cfg, n)
    ids = TEACHER_EPISODE_OFFSET + np.arange(n)
    batch = collect(cfg, TeacherLabelled(student, teacher), [training_seed(run_seed, int(k)) for k in ids],
                    episode_ids=ids)
    learner.update_input_stats(batch)  # the actor normalises its input with the teacher's statistics
    x = torch.from_numpy(batch.inputs)  # (N, T, W, D)
    a = torch.from_numpy(batch.actions).float()  # (N, T, W)
    gen = torch.Generator().manual_seed(int(run_seed) * 100_003 + 7)
    if learner.mode == "mappo":  # one shared actor on every jammer's samples
        errors = [_fit(learner.actors[0], x.reshape(-1, x.shape[-1]), a.reshape(-1), tcfg.imitation_epochs, gen)]
    else:  # IPPO: each jammer's actor on its own samples
        errors = [_fit(actor, x[:, :, w].reshape(-1, x.shape[-1]), a[:, :, w].reshape(-1), tcfg.imitation_epochs, gen)
                  for w, actor in enumerate(learner.actors)]
    return {"teacher": tcfg.imitation_teacher, "episodes": n,
            "teacher_all_jammed_pct": batch.metrics()["all_jammed_pct"],
            "action_mse": float(np.mean(errors))}
