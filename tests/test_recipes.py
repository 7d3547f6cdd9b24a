"""Training recipes: the paper recipe reproduces the committed runs bit for bit, every learner option
is a validated field, resume state works for any optimizer layout, and the best recipe learns."""
import csv
from pathlib import Path

import numpy as np
import pytest
import torch

from jam_agent.checkpoint import load_policy
from jam_agent.team import JammerTeam, make_actor
from jam_sim.config import ConfigError, load_scenario, recipe_names
from jam_sim.world import team_rewards
from jam_training.evaluation.evaluate import evaluate
from jam_training.learning.mappo import RunningMeanStd, explained_variance
from jam_training.learning.train import train_run

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "results" / "runs" / "paper_2v2" / "mappo" / "seed0" / "curve.csv"
SMALL = {"world.episode_steps": 40, "filter.num_particles": 64, "training.episodes_per_update": 2,
         "training.checkpoint_every": 1}


def _rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_paper_recipe_reproduces_the_committed_table_iii_run(tmp_path):
    """The first two updates of the committed MAPPO seed 0 (5000-episode Table III run), redone.

    What the episodes give (jamming, reward) is reproduced exactly, both updates. The losses only to
    float32 rounding: torch's CPU kernels sum in an order that depends on the CPU's instruction set
    (MKL and ATen dispatch AVX2 or AVX-512 kernels), so the committed numbers are bit for bit only on
    the kind of CPU that made them; on another, the actor loss and KL (small differences of near-equal
    terms) move by about 1e-5 absolute, the value loss and entropy by 1e-4 relative at most."""
    cfg = load_scenario("paper_2v2", recipe="paper")
    train_run(cfg, "mappo", 0, tmp_path / "run", episodes=20, progress=False)
    committed, redone = _rows(COMMITTED)[:2], _rows(tmp_path / "run" / "curve.csv")
    for old, new in zip(committed, redone, strict=True):
        for k in ("all_jammed_pct", "mean_episode_reward"):
            assert float(new[k]) == float(old[k]), k
        for k in ("value_loss", "entropy"):
            assert float(new[k]) == pytest.approx(float(old[k]), rel=1e-3), k
        for k in ("actor_loss", "approx_kl"):
            assert float(new[k]) == pytest.approx(float(old[k]), abs=5e-5), k


def test_recipes_are_named_layers_between_scenario_and_overrides():
    assert {"paper", "best"} <= set(recipe_names())
    paper, best = load_scenario("paper_2v2"), load_scenario("paper_2v2", recipe="best")
    assert paper.training.recipe == "paper" and best.training.recipe == "best"
    assert paper.training == type(paper.training)()  # the paper recipe is the schema's defaults
    assert best.training.separate_optimizers and best.training.value_normalization
    # an explicit override wins over the recipe; the recipe can be named in the overrides too
    assert load_scenario("paper_2v2", {"training.clip": 0.3}, recipe="best").training.clip == 0.3
    assert load_scenario("paper_2v2", {"training.recipe": "best"}).training.separate_optimizers
    with pytest.raises(ConfigError, match="unknown training recipe 'nope'"):
        load_scenario("paper_2v2", recipe="nope")
    with pytest.raises(ConfigError, match="training.value_loss"):
        load_scenario("paper_2v2", {"training.value_loss": "l1"})
    with pytest.raises(ConfigError, match="policy.critic_input"):
        load_scenario("paper_2v2", {"policy.critic_input": "oracle"})


def test_another_recipe_over_a_dumped_configuration_replaces_the_recipe_it_was_dumped_with(tmp_path):
    """`jam config --recipe best > best.yaml`, then `--scenario best.yaml --recipe paper`: the paper
    recipe's configuration, not the best values under the paper's name (the paper recipe sets no
    field, so they stayed). The file's own fields that no recipe sets stay as they are."""
    best = load_scenario("paper_2v2", {"world.episode_steps": 50}, recipe="best")
    dumped = tmp_path / "best.yaml"
    dumped.write_text(best.to_yaml())
    assert load_scenario(dumped) == best  # the file alone: what was dumped
    paper = load_scenario(dumped, recipe="paper")
    expected = load_scenario("paper_2v2", {"world.episode_steps": 50})
    assert paper.training == expected.training and paper.policy == expected.policy
    assert paper.filter == expected.filter and paper.world.episode_steps == 50
    assert load_scenario(dumped, recipe="best") == best
    renamed = tmp_path / "old.yaml"  # a file naming a recipe since renamed: --recipe paper still loads it
    renamed.write_text(best.to_yaml().replace("recipe: best", "recipe: best_2025"))
    assert load_scenario(renamed, recipe="paper").training.recipe == "paper"


def test_team_reward_counts_adversaries_jammed_by_anyone():
    jammed = np.array([[True, True], [True, False], [False, False]])
    np.testing.assert_array_equal(team_rewards(jammed, 2), [[2, 2], [1, 1], [-2, -2]])


def test_the_all_jammed_bonus_pays_m_more_only_when_every_adversary_is_jammed():
    jammed = np.array([[True, True, True], [True, True, False], [False, False, False]])
    np.testing.assert_array_equal(team_rewards(jammed, 2, all_jammed_bonus=True), [[6, 6], [2, 2], [-3, -3]])
    assert load_scenario("paper_2v3", {"training.train_reward": "team_all_jammed"}).training.train_reward \
        == "team_all_jammed"


def test_running_mean_std_is_exact_over_batches():
    rng = np.random.default_rng(0)
    data = rng.normal(3.0, 2.0, size=(1000, 3))
    rms = RunningMeanStd((3,))
    for chunk in np.array_split(data, 7):
        rms.update(chunk)
    np.testing.assert_allclose(rms.mean, data.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(rms.var, data.var(axis=0), rtol=1e-10)
    y = data[:, 0]
    assert explained_variance(y, y) == 1.0  # a perfect critic
    assert explained_variance(np.full_like(y, y.mean()), y) == pytest.approx(0.0, abs=1e-12)  # a constant one
    assert explained_variance(0.5 * y + 0.5 * y.mean(), y) == pytest.approx(0.75)  # half of each deviation
    assert np.isnan(explained_variance(y, np.full_like(y, 2.0)))  # constant returns: undefined


@pytest.mark.parametrize("overrides", [
    {},  # the best recipe itself: separate optimizers, value and input normalization, global state
    {"training.separate_optimizers": False, "policy.critic_input": "global_state", "training.value_loss": "mse"},
])
def test_any_recipe_resumes_bit_identically(tmp_path, overrides, interrupt_collection):
    """Interrupted after its second update (as by Ctrl-C), then resumed: the same policy as a run
    never interrupted, schedules (LR annealing) and running statistics included."""

    cfg = load_scenario("paper_2v2", {**SMALL, **overrides}, recipe="best")
    full = train_run(cfg, "mappo", 2, tmp_path / "full", episodes=8, progress=False)
    restore_collection = interrupt_collection(3)
    with pytest.raises(KeyboardInterrupt):
        train_run(cfg, "mappo", 2, tmp_path / "part", episodes=8, progress=False)
    restore_collection()
    resumed = train_run(cfg, "mappo", 2, tmp_path / "part", episodes=8, progress=False)
    assert resumed["policy_version"] == full["policy_version"]
    rows = _rows(tmp_path / "part" / "curve.csv")
    assert {"explained_variance", "actor_grad_norm", "critic_grad_norm", "policy_std"} <= set(rows[0])
    assert all(float(r["critic_grad_norm"]) > 0 and float(r["policy_std"]) > 0 for r in rows)


@pytest.mark.parametrize("recipe", ["best", "paper"])
def test_threads_speed_up_collection_and_update_without_changing_the_result(tmp_path, recipe):
    """Two threads run the collector's filters in parallel, each minibatch's critic beside its
    actor, and the forwards over the whole batch (the values, the surrogate after the update) in
    halves: actor and critic (weights and Adam state) end bit-identical, over several updates (the
    critic's values feed the next update's advantages), with separate or joint clipping, and every
    logged number of the curve is the same."""
    from jam_training.learning.train import load_learner

    cfg = load_scenario("paper_2v2", SMALL, recipe=recipe)
    one = train_run(cfg, "mappo", 1, tmp_path / "one", episodes=6, progress=False, num_threads=1)
    two = train_run(cfg, "mappo", 1, tmp_path / "two", episodes=6, progress=False, num_threads=2)
    assert one["policy_version"] == two["policy_version"] and one["updates"] == 3
    curves = [[{k: v for k, v in r.items() if k != "seconds"} for r in _rows(tmp_path / run / "curve.csv")]
              for run in ("one", "two")]
    assert curves[0] == curves[1] and len(curves[0]) == 3
    a, b = (load_learner(tmp_path / run / "checkpoint.safetensors", cfg, "mappo", 1) for run in ("one", "two"))
    for x, y in zip(a.critics[0].state_dict().values(), b.critics[0].state_dict().values()):
        assert torch.equal(x, y)
    for x, y in zip(a.optimizers, b.optimizers):
        assert all(torch.equal(u, v) for su, sv in zip(x.state_dict()["state"].values(), y.state_dict()["state"].values())
                   for u, v in zip(su.values(), sv.values()))


def test_resume_with_another_configuration_is_refused(tmp_path):
    from jam_agent.checkpoint import CheckpointError

    cfg = load_scenario("paper_2v2", SMALL, recipe="best")
    train_run(cfg, "mappo", 0, tmp_path / "run", episodes=2, progress=False)
    other = cfg.with_overrides({"training.clip": 0.3})
    with pytest.raises(ConfigError, match="another configuration .*training.clip"):  # finished
        train_run(other, "mappo", 0, tmp_path / "run", episodes=2, progress=False)
    (tmp_path / "run" / "done.json").unlink()  # as if interrupted: the checkpoint says the same, naming the field
    with pytest.raises(CheckpointError, match=r"another configuration \(training.clip is 0.2 there, 0.3 here\)"):
        train_run(other, "mappo", 0, tmp_path / "run", episodes=2, progress=False)
    # how often it checkpoints is bookkeeping: an interrupted run resumes with another checkpoint_every
    sparser = cfg.with_overrides({"training.checkpoint_every": 7})
    assert train_run(sparser, "mappo", 0, tmp_path / "run", episodes=2, progress=False)["episodes"] == 2


def test_a_finished_run_answers_only_for_the_run_it_is(tmp_path):
    """Asked again with its own settings, a finished run is returned as it is; asked with another
    configuration, seed or budget it is refused by name, since its results would pass for that run's.
    A run whose schedules count to its total (the best recipe anneals the learning rate) is not
    trained on past it, nor resumed towards another total; one without schedules is."""
    import json

    best = load_scenario("paper_2v2", SMALL, recipe="best")
    done = train_run(best, "mappo", 0, tmp_path / "best", episodes=2, progress=False)
    again = train_run(best, "mappo", 0, tmp_path / "best", episodes=2, progress=False)
    assert again == done | {"already_finished": True} and done["already_finished"] is False
    # the caller is told where the policy is; done.json names it from its own directory
    assert done["policy"] == str(tmp_path / "best" / "policy.safetensors")
    assert json.loads((tmp_path / "best" / "done.json").read_text())["policy"] == "policy.safetensors"
    # a run finished before a field joined the schema (recorded without it) is still this run, and
    # how often it checkpointed does not make it another
    older = json.loads((tmp_path / "best" / "done.json").read_text())
    del older["config"]["training"]["entropy_coef_final"]
    (tmp_path / "best" / "done.json").write_text(json.dumps(older))
    assert train_run(best.with_overrides({"training.checkpoint_every": 7}), "mappo", 0, tmp_path / "best",
                     episodes=2, progress=False)["policy_version"] == done["policy_version"]
    for cfg, seed, episodes, match in [
            (best.with_overrides({"sensing.bearing_noise_std": 0.2}), 0, 2, "sensing.bearing_noise_std is 0.1"),
            (best, 1, 2, "seed 0, not mappo seed 1"), (best, 0, 1, "2 episodes, more than the 1 asked"),
            (best, 0, 4, "schedules ran to that total")]:
        with pytest.raises(ConfigError, match=match):
            train_run(cfg, "mappo", seed, tmp_path / "best", episodes=episodes, progress=False)
    (tmp_path / "best" / "done.json").unlink()  # as if interrupted: its checkpoint says the same
    for seed, episodes, match in [(1, 2, "seed 0, not 1"), (0, 4, "trains to 2 episodes")]:
        with pytest.raises(ConfigError, match=match):
            train_run(best, "mappo", seed, tmp_path / "best", episodes=episodes, progress=False)
    paper = load_scenario("paper_2v2", SMALL, recipe="paper")  # constant learning rate and entropy
    train_run(paper, "mappo", 0, tmp_path / "paper", episodes=2, progress=False)
    assert train_run(paper, "mappo", 0, tmp_path / "paper", episodes=4, progress=False)["episodes"] == 4


def test_own_then_unowned_puts_the_adversaries_nobody_owns_in_the_same_slots_for_every_jammer():
    from jam_agent.observation import InputFormat, ObservationBuilder, adversary_order_of

    assert [adversary_order_of("own_then_unowned", w, 2, 3) for w in range(2)] == [[0, 2, 1], [1, 2, 0]]
    assert [adversary_order_of("own_then_unowned", w, 2, 4) for w in range(2)] == [[0, 2, 3, 1], [1, 2, 3, 0]]
    assert [adversary_order_of("own_first", w, 2, 3) for w in range(2)] == [[0, 1, 2], [1, 2, 0]]
    for w in range(3):  # more jammers than adversaries, and 2v2: the same as own_first
        assert adversary_order_of("own_then_unowned", w, 3, 2) == adversary_order_of("own_first", w, 3, 2)
    assert adversary_order_of("own_then_unowned", 1, 2, 2) == adversary_order_of("own_first", 1, 2, 2) == [1, 0]
    # the builder lists each jammer's beliefs in that order: adversary 2 (unowned in 2v3) sits in slot 1
    cfg = load_scenario("paper_2v3", {"policy.adversary_order": "own_then_unowned"}, recipe="best")
    fmt = InputFormat.from_config(cfg)
    plain = ObservationBuilder(cfg, fmt._replace(adversary_order="fixed"), 1)
    ordered = ObservationBuilder(cfg, fmt, 1)
    bearings = np.array([[[0.1, -0.2, 0.3], [0.2, 0.0, -0.3]]])
    plain.reset([5]), ordered.reset([5])
    x, y = plain(bearings, np.zeros((1, 2))), ordered(bearings, np.zeros((1, 2)))
    per = (x.shape[-1] - 1 - 2) // 3  # phi, then per-adversary features, then the one-hot index
    slots = lambda a, w: a[0, w, 1:1 + 3 * per].reshape(3, per)  # noqa: E731
    for w, order in enumerate(([0, 2, 1], [1, 2, 0])):
        np.testing.assert_array_equal(slots(y, w), slots(x, w)[order])


def test_at_2v2_own_then_unowned_trains_the_very_policy_own_first_does(tmp_path):
    """So the best recipe's 2v2 runs stand whichever of the two orders it names."""
    runs = [train_run(load_scenario("paper_2v2", {**SMALL, "policy.adversary_order": order}, recipe="best"), "mappo",
                      3, tmp_path / order, episodes=4, progress=False) for order in ("own_first", "own_then_unowned")]
    assert runs[0]["policy_version"] == runs[1]["policy_version"]


def test_best_recipe_policy_file_carries_its_whole_input_format(tmp_path):
    cfg = load_scenario("paper_2v2", SMALL, recipe="best")
    train_run(cfg, "mappo", 0, tmp_path / "run", episodes=2, progress=False)
    ckpt = load_policy(tmp_path / "run" / "policy.safetensors", load_scenario("paper_2v2"))  # a paper-config agent
    a = ckpt.actor
    assert (a.encoding, a.index_size, a.adversary_order) == (cfg.filter.encoding, 2, cfg.policy.adversary_order)
    assert a.norm is not None and not torch.equal(a.norm.std, torch.ones_like(a.norm.std))  # statistics frozen in
    assert a.log_std is not None
    # the filters' process noise it was trained with comes along: a paper-config agent predicts with it
    assert a.process_noise_std == cfg.filter.process_noise_std != load_scenario("paper_2v2").filter.process_noise_std
    team = JammerTeam(load_scenario("paper_2v2"), a, 1)
    assert team.filters.process_noise_std == cfg.filter.process_noise_std
    team.set_actor(make_actor(load_scenario("paper_2v2")))  # a hot swap back to a paper policy
    assert team.filters.process_noise_std == load_scenario("paper_2v2").filter.process_noise_std


def test_the_shipped_default_is_a_best_recipe_policy_acting_deterministically():
    from jam_agent.policies import default_policy_path

    ckpt = load_policy(default_policy_path(), load_scenario("paper_2v2"))
    assert ckpt.acting_mode == "deterministic" and ckpt.metadata["recipe"] == "best"
    best = load_scenario("paper_2v2", recipe="best")
    assert (ckpt.actor.encoding, ckpt.actor.process_noise_std) == (best.filter.encoding, best.filter.process_noise_std)


@pytest.mark.slow
def test_best_recipe_learns_to_jam_far_above_the_fixed_beam(tmp_path):
    """A small fixed-seed budget (300 episodes, about half a minute): the policy must split the two
    adversaries between the jammers and track them (97 % when written). A fixed beam jams both about
    13 % of steps, an untrained actor about 10 %, a shared actor that cannot tell the jammers apart
    about 36 % (both jammers on the leader); a recipe that stops learning (wrong advantage sign,
    broken index, order or normalization, detached critic) stays far below the bar."""
    cfg = load_scenario("paper_2v2", recipe="best")
    train_run(cfg, "mappo", 0, tmp_path / "run", episodes=300, progress=False)
    learned = evaluate(cfg, "mappo_det", 20, 1, str(tmp_path / "run"), progress=False)
    fixed = evaluate(cfg, "fixed", 20, 1, progress=False)
    assert learned["all_jammed_pct"]["mean"] >= 85.0, learned["all_jammed_pct"]
    assert learned["all_jammed_pct"]["mean"] >= fixed["all_jammed_pct"]["mean"] + 60.0


def test_malformed_input_format_metadata_is_refused_with_a_reason(tmp_path):
    from safetensors import safe_open
    from safetensors.torch import save_file

    from jam_agent.checkpoint import CheckpointError, save_policy

    cfg = load_scenario("paper_2v2", recipe="best")
    good = tmp_path / "good.safetensors"
    save_policy(good, make_actor(cfg, 0), cfg)
    with safe_open(str(good), framework="pt") as f:
        meta, tensors = dict(f.metadata()), {k: f.get_tensor(k) for k in f.keys()}
    for key, value in (("belief_velocity", "maybe"), ("adversary_order", "sideways"), ("jammer_index_size", "x")):
        bad = tmp_path / f"bad_{key}.safetensors"
        save_file(tensors, str(bad), metadata={**meta, key: value})
        with pytest.raises(CheckpointError):
            load_policy(bad, load_scenario("paper_2v2"))


def test_tensorboard_gets_every_curve_column_at_each_update(tmp_path):
    """`jam train --tensorboard`: each curve.csv column (jamming, losses, explained variance, the
    gradient norms before clipping, the policy's std, ...) as a scalar per update, at its episode
    count, with the same values as the curve."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from jam_training.learning.train import CURVE_FIELDS

    cfg = load_scenario("paper_2v2", SMALL, recipe="best")
    train_run(cfg, "mappo", 0, tmp_path / "run", episodes=6, progress=False, tensorboard=True)
    events = EventAccumulator(str(tmp_path / "run" / "tensorboard"))
    events.Reload()
    rows = _rows(tmp_path / "run" / "curve.csv")
    expected = [k for k in CURVE_FIELDS if k not in ("update", "episodes")]
    assert set(events.Tags()["scalars"]) == set(expected)
    for k in expected:
        logged = events.Scalars(k)
        assert [e.step for e in logged] == [int(r["episodes"]) for r in rows] == [2, 4, 6]
        assert [e.value for e in logged] == pytest.approx([float(r[k]) for r in rows], rel=1e-6), k
