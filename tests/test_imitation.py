"""The imitation warm start (training.imitation_teacher): the actor learns the teacher's actions on
its own inputs, deterministically, and a run says what it was warm-started with."""
import json

import numpy as np
import pytest
import torch
from jam_agent.baselines import make_baseline
from jam_agent.team import JammerTeam
from jam_sim.config import ConfigError, load_scenario
from jam_training.learning.imitation import TEACHER_EPISODE_OFFSET, TeacherLabelled, imitation_warm_start
from jam_training.learning.rollouts import collect
from jam_training.learning.train import new_learner, train_run, training_seed

SMALL = {"world.episode_steps": 60, "filter.num_particles": 64, "training.episodes_per_update": 2}


def _cfg(**extra):
    return load_scenario("paper_2v3", {**SMALL, **extra}, recipe="best")


def _teacher_samples(cfg, learner, seeds):
    """Held-out (student input, teacher action) pairs of the heuristic_unowned teacher."""
    team = TeacherLabelled(JammerTeam(cfg, learner.acting(), len(seeds)), make_baseline("heuristic_unowned", cfg,
                                                                                        len(seeds)))
    batch = collect(cfg, team, seeds)
    return torch.from_numpy(batch.inputs.reshape(-1, batch.inputs.shape[-1])), torch.from_numpy(
        batch.actions.reshape(-1)).float()


def _mse(actor, x, a) -> float:
    with torch.no_grad():
        return float((actor(x)[0] - a).pow(2).mean())


def test_a_teacher_needs_episodes_and_a_known_name():
    with pytest.raises(ConfigError, match="imitation_teacher"):
        _cfg(**{"training.imitation_teacher": "heuristic_unowned"})  # no episodes
    with pytest.raises(ConfigError, match="imitation_teacher"):
        _cfg(**{"training.imitation_teacher": "random", "training.imitation_episodes": 2})  # not a teacher
    with pytest.raises(ConfigError, match="imitation_episodes"):
        _cfg(**{"training.imitation_teacher": "oracle", "training.imitation_episodes": -1})


def test_the_warm_start_fits_the_teachers_actions_on_held_out_episodes_and_keeps_the_std():
    cfg = _cfg(**{"training.imitation_teacher": "heuristic_unowned", "training.imitation_episodes": 16,
                  "training.imitation_epochs": 50})
    learner = new_learner(cfg, "mappo", 0)
    log_std = learner.actors[0].log_std.detach().clone()
    held_out = [training_seed(0, 10_000 + k) for k in range(3)]  # neither teacher nor PPO episodes
    info = imitation_warm_start(learner, cfg, 0, "belief")
    x, a = _teacher_samples(cfg, learner, held_out)  # the inputs as normalised after the warm start
    fresh = new_learner(cfg, "mappo", 0)
    fresh.actors[0].norm.load_state_dict(learner.actors[0].norm.state_dict())  # so that only the fit differs
    before, after = _mse(fresh.actors[0], x, a), _mse(learner.actors[0], x, a)
    assert after < 0.3 * before, (before, after)  # the untrained actor's zero step is 0.1 rad rms off
    assert after < 0.0045  # rms error under a quarter of the beam's half-width (0.26 rad)
    assert torch.equal(learner.actors[0].log_std, log_std)  # PPO starts from the recipe's exploration
    assert info["teacher"] == "heuristic_unowned" and info["episodes"] == 16
    assert info["teacher_all_jammed_pct"] > 50  # the rule jamming as it does (73 % on these short episodes)
    assert TEACHER_EPISODE_OFFSET + 16 < training_seed(1, 0) - training_seed(0, 0)  # disjoint from other runs


def test_a_warm_started_run_records_its_teacher_and_differs_from_a_cold_one(tmp_path):
    cfg = _cfg(**{"training.imitation_teacher": "heuristic_unowned", "training.imitation_episodes": 2})
    warm = train_run(cfg, "mappo", 0, tmp_path / "warm", episodes=2, progress=False)
    assert train_run(cfg, "mappo", 0, tmp_path / "again", episodes=2, progress=False)["policy_version"] == \
        warm["policy_version"]  # deterministic under the seed
    cold = train_run(_cfg(), "mappo", 0, tmp_path / "cold", episodes=2, progress=False)
    assert warm["imitation"]["teacher"] == "heuristic_unowned" and warm["imitation"]["episodes"] == 2
    assert json.loads((tmp_path / "warm" / "done.json").read_text())["imitation"] == warm["imitation"]
    assert "imitation" not in cold and not (tmp_path / "cold" / "imitation.json").exists()
    assert warm["policy_version"] != cold["policy_version"]
    assert np.isfinite(warm["imitation"]["action_mse"])
    ippo = train_run(cfg, "ippo", 0, tmp_path / "ippo", episodes=2, progress=False)  # each jammer's actor its own
    assert np.isfinite(ippo["imitation"]["action_mse"])
