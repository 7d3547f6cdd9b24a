"""The env for MARL libraries: PettingZoo's own API and state tests, seeding, infos, spaces, and the
observation it shares with the project's trainer."""
import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test
from pettingzoo.test.state_test import state_test
from pettingzoo.utils.conversions import parallel_to_aec

from jam_agent.env import JammingParallelEnv
from jam_agent.team import JammerTeam, make_actor
from jam_sim.config import ConfigError, load_scenario
from jam_sim.world import BatchedWorld, global_state


def _random_episode(env, seed=None, steps=None, action_seed=0):
    """obs, rewards and infos of one episode with random actions (fixed action stream)."""
    g = np.random.default_rng(action_seed)
    obs, infos = env.reset(seed=seed)
    out = [(obs, None, infos)]
    for _ in range(steps or env.cfg.world.episode_steps):
        actions = {a: g.uniform(-1, 1, 1).astype(np.float32) for a in env.agents}
        obs, rew, _, trunc, infos = env.step(actions)
        out.append((obs, rew, infos))
        if all(trunc.values()):
            break
    return out


def test_pettingzoo_parallel_api():
    parallel_api_test(JammingParallelEnv(seed=0), num_cycles=450)
    parallel_api_test(JammingParallelEnv(observation="raw", seed=0), num_cycles=50)
    parallel_api_test(JammingParallelEnv(load_scenario("paper_2v3", recipe="best"), seed=0), num_cycles=50)


@pytest.mark.parametrize("recipe", ["paper", "best"])
def test_pettingzoo_state_test_passes_without_warnings(recipe):
    cfg = load_scenario("paper_2v2", recipe=recipe)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "probably too high", "outside of its space", ... fail the test
        state_test(parallel_to_aec(JammingParallelEnv(cfg, seed=0)), JammingParallelEnv(cfg, seed=0),
                   num_cycles=cfg.world.episode_steps + 10)


def test_state_is_the_critics_global_state_and_lies_in_state_space(cfg):
    env = JammingParallelEnv(cfg, seed=3)
    env.reset(seed=7)
    world = BatchedWorld(cfg, 1)
    world.reset([7])
    g = np.random.default_rng(0)
    for t in range(cfg.world.episode_steps):
        s = env.state()
        assert np.array_equal(s, global_state(cfg, world.pos[0], world.beams[0], t))
        assert env.state_space.contains(s)
        a = g.uniform(-3, 3, 2)
        env.step({"jammer_0": np.array([a[0]], np.float32), "jammer_1": np.array([a[1]], np.float32)})
        world.step(a.astype(np.float32).astype(np.float64)[None])
    assert env.state()[-1] == 1.0 and env.state_space.contains(env.state())


def test_reset_infos_carry_the_keys_dtypes_and_shapes_of_step_infos(cfg):
    env = JammingParallelEnv(load_scenario("paper_2v3"), seed=0)
    _, reset_infos = env.reset()
    _, _, _, _, step_infos = env.step({a: np.zeros(1, np.float32) for a in env.agents})
    assert reset_infos.keys() == step_infos.keys()
    for agent in step_infos:
        assert reset_infos[agent].keys() == step_infos[agent].keys() == {"jammed", "jammed_any"}
        for k, v in step_infos[agent].items():
            r = reset_infos[agent][k]
            assert (r.dtype, r.shape) == (v.dtype, v.shape) == (np.bool_, (3,)), k
            assert not r.any()  # nothing is jammed before the first beam acts


def test_step_before_reset_says_to_call_reset_first(cfg):
    """step() before any reset() (the walkthrough was told its episode had finished), and after the
    last step of an episode: each says to call reset()."""
    env = JammingParallelEnv(cfg, seed=0)
    actions = {a: np.zeros(1, np.float32) for a in env.possible_agents}
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\): call reset\(\) first"):
        env.step(actions)
    env.reset(seed=0)
    for _ in range(cfg.world.episode_steps):
        env.step(actions)
    with pytest.raises(RuntimeError, match=r"finished episode; call reset\(\)"):
        env.step(actions)


def test_a_missing_extra_misshapen_or_non_finite_action_is_refused_by_name(cfg):
    """A diverging policy's NaN, a missing agent or an action of the wrong shape held the beam (or
    took element 0) silently; each is a ValueError naming it, and the episode goes on with a good one."""
    env = JammingParallelEnv(cfg, seed=0)
    env.reset(seed=0)
    good = {a: np.zeros(1, np.float32) for a in env.possible_agents}
    first, second = env.possible_agents
    for bad, match in [({first: good[first]}, f"missing \\['{second}'\\]"),
                       ({**good, "jammer_9": good[first]}, "unknown \\['jammer_9'\\]"),
                       ({**good, first: np.zeros(2)}, f"action of {first} must be one number .*shape \\(2,\\)"),
                       ({**good, second: np.array([np.nan])}, f"action of {second} is nan")]:
        with pytest.raises(ValueError, match=match):
            env.step(bad)
    assert env.step({**good, first: 0.1})[0][first] is not None  # a scalar is one number too


def test_copies_given_different_seeds_or_none_see_different_episodes(cfg):
    def first_bearings(env, resets):
        return [env.reset()[0]["jammer_0"].copy() for _ in range(resets)]

    a = first_bearings(JammingParallelEnv(cfg, seed=1), 3)
    b = first_bearings(JammingParallelEnv(cfg, seed=2), 3)
    c, d = (first_bearings(JammingParallelEnv(cfg), 3) for _ in range(2))
    for x, y in ((a, b), (c, d), (a, c)):
        assert not any(np.array_equal(p, q) for p in x for q in y)
    # successive resets without a seed are fresh episodes; one seed reproduces the sequence
    assert not np.array_equal(a[0], a[1])
    assert all(np.array_equal(p, q) for p, q in zip(a, first_bearings(JammingParallelEnv(cfg, seed=1), 3)))
    env = JammingParallelEnv(cfg)
    env.reset(seed=5)
    after_seed = [env.reset()[0]["jammer_0"] for _ in range(2)]
    env2 = JammingParallelEnv(cfg, seed=99)
    env2.reset(seed=5)
    assert all(np.array_equal(p, env2.reset()[0]["jammer_0"]) for p in after_seed)


def test_reset_with_a_seed_plays_that_episode_seed_of_the_core(cfg):
    """Same seed, same actions: the ParallelEnv's rewards equal the batched world's."""
    env = JammingParallelEnv(cfg)
    env.reset(seed=4)
    assert env.episode_seed == 4
    world = BatchedWorld(cfg, 1)
    world.reset([4])
    g = np.random.default_rng(3)
    for _ in range(100):
        a = g.normal(0, 0.3, 2).astype(np.float32)
        _, rew, _, _, _ = env.step({"jammer_0": a[:1], "jammer_1": a[1:]})
        res = world.step(a.astype(np.float64)[None])
        assert [rew["jammer_0"], rew["jammer_1"]] == list(res.rewards[0])


@pytest.mark.parametrize("scenario,recipe", [("paper_2v2", "paper"), ("paper_2v2", "best"), ("paper_2v4", "best")])
def test_observations_are_the_trainers_actor_inputs(scenario, recipe):
    """The env's observation is, bit for bit, what the trainer's team feeds the actor."""
    cfg = load_scenario(scenario, recipe=recipe)
    env = JammingParallelEnv(cfg)
    team = JammerTeam(cfg, make_actor(cfg, 0), 1)
    world = BatchedWorld(cfg, 1)
    obs, _ = env.reset(seed=11)
    bearings = world.reset([11])
    team.reset([11])
    for _ in range(30):
        d = team.decide(bearings, world.beams.copy())
        for w, agent in enumerate(env.possible_agents):
            assert np.array_equal(obs[agent], d.inputs[0, w]), agent
            assert env.observation_space(agent).contains(obs[agent])
        acts = d.actions.astype(np.float32)
        obs, *_ = env.step({agent: acts[0, w:w + 1] for w, agent in enumerate(env.possible_agents)})
        bearings = world.step(acts.astype(np.float64)).bearings


def test_spaces_are_tight(cfg):
    env = JammingParallelEnv(load_scenario("paper_2v2", recipe="best"))
    space = env.observation_space("jammer_0")
    # [phi, (relative mean, variance) x 2, one-hot x 2]
    assert np.allclose(space.low, [-np.pi / 2, -np.pi, 0, -np.pi, 0, 0, 0], atol=1e-6)
    assert np.allclose(space.high, [np.pi / 2, np.pi, 1, np.pi, 1, 1, 1], atol=1e-6)
    assert np.allclose(env.action_space("jammer_0").high, [np.pi])
    slew = cfg.with_overrides({"beam.max_slew_deg": 20.0})
    assert np.allclose(JammingParallelEnv(slew).action_space("jammer_0").high, [np.radians(20.0)])
    # every observation of a random episode lies in the box (raw bearings too)
    for mode in ("belief", "raw"):
        e = JammingParallelEnv(cfg, observation=mode, seed=0)
        for obs, _, _ in _random_episode(e):
            assert all(e.observation_space(a).contains(o) for a, o in obs.items())


# -- the batched TorchRL env ---------------------------------------------------------------------

def test_torchrl_env_specs_pass_check_env_specs():
    from torchrl.envs.utils import check_env_specs

    from jam_training.marl.torchrl_env import JammingTorchEnv

    for scenario, recipe, mode in (("paper_2v2", "paper", "belief"), ("paper_2v3", "best", "belief"),
                                   ("paper_2v2", "paper", "raw")):
        check_env_specs(JammingTorchEnv(load_scenario(scenario, recipe=recipe), 3, seed=0, observation=mode))


@pytest.mark.parametrize("recipe", ["paper", "best"])
def test_torchrl_env_is_bit_identical_to_single_pettingzoo_envs(recipe):
    """E batched environments == E JammingParallelEnv's on the episode seeds the batch drew, over an
    episode end and the automatic reset into the next episodes."""
    import torch

    from jam_training.marl.torchrl_env import JammingTorchEnv

    cfg = load_scenario("paper_2v2", {"world.episode_steps": 6}, recipe=recipe)
    E, W = 3, cfg.num_jammers
    env = JammingTorchEnv(cfg, E, seed=42)
    g = np.random.default_rng(0)
    td = env.reset()
    singles = [JammingParallelEnv(cfg) for _ in range(E)]
    agents = singles[0].possible_agents
    for _ in range(2):
        seeds = td["episode_seed"].tolist()
        assert len(set(seeds)) == E  # every copy plays its own episode
        obs = [s.reset(seed=k)[0] for s, k in zip(singles, seeds)]
        for t in range(cfg.world.episode_steps):
            for e in range(E):
                assert np.array_equal(td["agents", "observation"][e].numpy(), np.stack([obs[e][a] for a in agents]))
                assert np.array_equal(td["state"][e].numpy(), singles[e].state())
            actions = g.uniform(-2, 2, (E, W, 1)).astype(np.float32)
            td.set(("agents", "action"), torch.from_numpy(actions))
            out, td = env.step_and_maybe_reset(td)
            for e in range(E):
                o, rew, term, trunc, info = singles[e].step({a: actions[e, w] for w, a in enumerate(agents)})
                obs[e] = o
                nxt = out["next"]
                assert nxt["agents", "reward"][e, :, 0].tolist() == [rew[a] for a in agents]
                for key in ("jammed", "jammed_any"):
                    assert np.array_equal(nxt["agents", "info", key][e].numpy(), np.stack([info[a][key] for a in agents]))
                assert bool(nxt["truncated"][e]) == trunc[agents[0]] == (t == cfg.world.episode_steps - 1)
                assert not bool(nxt["terminated"][e]) and not term[agents[0]]
                if t < cfg.world.episode_steps - 1:
                    assert np.array_equal(nxt["agents", "observation"][e].numpy(), np.stack([o[a] for a in agents]))
        assert td["episode_seed"].tolist() != seeds  # the automatic reset drew fresh episodes


def test_torchrl_env_plays_given_episode_seeds_and_refuses_partial_resets():
    import torch
    from tensordict import TensorDict

    from jam_training.marl.torchrl_env import JammingTorchEnv

    cfg = load_scenario("paper_2v2")
    env = JammingTorchEnv(cfg, 2)
    td = env.reset(TensorDict({"episode_seed": torch.tensor([7, 9])}, batch_size=[2]))
    assert td["episode_seed"].tolist() == [7, 9]
    single = JammingParallelEnv(cfg)
    assert np.array_equal(td["agents", "observation"][1, 0].numpy(), single.reset(seed=9)[0]["jammer_0"])
    with pytest.raises(ValueError, match="lockstep"):
        env.reset(TensorDict({"_reset": torch.tensor([[True], [False]])}, batch_size=[2]))
    fresh = JammingTorchEnv(cfg, 2)  # a step before any reset is refused by name (it was an AttributeError)
    with pytest.raises(RuntimeError, match=r"before reset\(\)"):
        fresh.step(fresh.rand_action(TensorDict({}, batch_size=[2])))


# -- BenchMARL --------------------------------------------------------------------------------------

TINY_EXPERIMENT = ["on_policy_collected_frames_per_batch=800", "on_policy_n_envs_per_worker=2",
                   "on_policy_n_minibatch_iters=2", "on_policy_minibatch_size=200", "evaluation_interval=800",
                   "evaluation_episodes=2"]


@pytest.mark.slow
def test_jam_marl_runs_two_benchmarl_iterations_and_evaluates_on_the_projects_episodes(tmp_path):
    """`jam marl`: two MAPPO iterations through BenchMARL (800 frames each = 2 episodes of 2 envs),
    the task's metric in BenchMARL's own logs, the policy saved without pickle, rebuilt, and
    re-evaluated to exactly the saved numbers on the common evaluation episodes."""
    import json
    import subprocess
    import sys

    from jam_training.marl.run import evaluate_policy, load_policy

    cmd = [sys.executable, "-m", "jam_training.cli", "marl", "--algorithm", "mappo", "--scenario", "paper_2v2",
           "--seeds", "0", "--episodes", "4", "--eval-episodes", "3", "--results", str(tmp_path), "--json"]
    for item in TINY_EXPERIMENT:
        cmd += ["--experiment", item]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    assert summary["label"].startswith("BenchMARL MAPPO (benchmarl 1.5.2")
    assert summary["training_episodes"] == 4 and 0.0 <= summary["all_jammed_pct"]["mean"] <= 100.0
    run = tmp_path / "paper_2v2" / "benchmarl_mappo" / "seed0"
    meta = json.loads((run / "run.json").read_text())
    assert meta["frames"] == 1600  # two iterations of 800 frames
    # all-jammed % reached BenchMARL's loggers, from collection and from evaluation
    for name in ("collection_all_jammed_pct.csv", "eval_all_jammed_pct.csv"):
        rows = [r.split(",") for r in next(run.glob(f"benchmarl/*/*/scalars/{name}")).read_text().split()]
        assert len(rows) >= 1 and all(0.0 <= float(v) <= 100.0 for _, v in rows), name
    table = json.loads((tmp_path / "paper_2v2" / "benchmarl_mappo" / "eval_benchmarl_mappo.json").read_text())
    assert table["strategy"] == "benchmarl_mappo" and table["seeds"] == 1 and set(table["per_seed"][0]) >= {
        "all_jammed_pct", "leader_jammed_pct"}
    policy, _ = load_policy(run)
    again = evaluate_policy(load_scenario("paper_2v2"), policy, 0, 3)
    saved = json.loads((run / "eval.json").read_text())
    assert again["all_jammed_pct"] == saved["all_jammed_pct"] and again["steps"] == 3 * 400
    assert summary["all_jammed_pct"]["mean"] == pytest.approx(saved["all_jammed_pct"])  # the row is that seed's
    # a finished seed is not trained again
    out2 = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out2.returncode == 0 and json.loads(out2.stdout.strip().splitlines()[-1]) == summary
    # ... nor taken for a run with other settings
    out3 = subprocess.run(cmd + ["--set", "sensing.bearing_noise_std=0.2"], capture_output=True, text=True, timeout=120)
    assert out3.returncode != 0 and "overrides" in out3.stderr and "--results" in out3.stderr, out3.stderr[-2000:]
    assert "Traceback" not in out3.stderr


def test_a_finished_marl_seed_is_reused_only_for_the_settings_it_was_trained_with(tmp_path):
    import json

    from jam_training.marl.run import train_one

    run = tmp_path / "seed0"
    run.mkdir()
    meta = {"episodes": 4, "overrides": {"sensing.bearing_noise_std": 0.1}, "experiment_overrides": {}}
    (run / "run.json").write_text(json.dumps(meta))
    (run / "eval.json").write_text(json.dumps({"all_jammed_pct": 50.0, "eval_episodes": 100}))
    (run / "done.json").write_text("{}")
    assert train_one("paper_2v2", "mappo", 0, 4, run, overrides={"sensing.bearing_noise_std": 0.1}) == {
        "all_jammed_pct": 50.0, "eval_episodes": 100}
    with pytest.raises(ConfigError, match="evaluated on 100 episodes, not 10"):
        train_one("paper_2v2", "mappo", 0, 4, run, 10, overrides={"sensing.bearing_noise_std": 0.1})
    for changed in ({"episodes": 8}, {"overrides": {"sensing.bearing_noise_std": 0.2}},
                    {"experiment_overrides": {"lr": 0.01}}):
        kwargs = {"episodes": 4, "overrides": {"sensing.bearing_noise_std": 0.1}, **changed}
        episodes = kwargs.pop("episodes")
        with pytest.raises(ConfigError, match=next(iter(changed))):
            train_one("paper_2v2", "mappo", 0, episodes, run, **kwargs)


def test_the_marl_table_row_holds_only_the_seeds_asked_for(tmp_path):
    import json

    from jam_training.marl.run import aggregate

    from jam_training.evaluation.evaluate import METRICS

    for seed in (0, 1):
        run = tmp_path / f"seed{seed}"
        run.mkdir()
        (run / "eval.json").write_text(json.dumps({**{k: 10.0 * (seed + 1) for k in METRICS}, "eval_episodes": 3}))
        (run / "run.json").write_text(json.dumps({"episodes": 4, "library_versions": {"benchmarl": "x"}}))
        (run / "done.json").write_text("{}")
    row = aggregate(tmp_path, "paper_2v2", "mappo", seeds=[1])
    assert row["seeds"] == 1 and row["all_jammed_pct"]["mean"] == 20.0
    assert aggregate(tmp_path, "paper_2v2", "mappo")["seeds"] == 2


def test_jam_marl_refuses_discrete_algorithms_and_unknown_fields_by_name(tmp_path):
    import subprocess
    import sys

    base = [sys.executable, "-m", "jam_training.cli", "marl", "--seeds", "0", "--results", str(tmp_path)]
    out = subprocess.run(base + ["--algorithm", "qmix"], capture_output=True, text=True, timeout=120)
    assert out.returncode != 0 and "qmix" in out.stderr and "continuous" in out.stderr and "Traceback" not in out.stderr
    out = subprocess.run(base + ["--experiment", "no_such_field=1"], capture_output=True, text=True, timeout=120)
    assert out.returncode != 0 and "no_such_field" in out.stderr and "Traceback" not in out.stderr


def test_task_metric_counts_steps_with_every_adversary_jammed():
    import torch
    from tensordict import TensorDict

    from jam_training.marl.benchmarl_task import all_jammed_pct

    flags = torch.tensor([[True, True], [True, False], [False, False], [True, True]])  # (T=4, M=2)
    jammed_any = flags[None, :, None, :].expand(1, 4, 2, 2)  # (E, T, W, M)
    batch = TensorDict({"next": {"agents": {"info": {"jammed_any": jammed_any}}}}, batch_size=[1, 4])
    assert all_jammed_pct(batch) == 50.0


def test_the_nodes_core_and_cli_never_import_the_marl_libraries():
    import subprocess
    import sys

    code = ("import sys, jam_training.cli, jam_training.live.launcher, jam_training.learning.train, "
            "jam_agent.agent_node, jam_agent.env, jam_sim.simulator_node\n"
            "loaded = [m for m in ('torchrl', 'tensordict', 'benchmarl') if m in sys.modules]\n"
            "sys.exit(f'imported {loaded}' if loaded else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_time_limit_is_a_truncation_by_default_and_a_termination_on_request(cfg):
    import torch

    from jam_training.marl.torchrl_env import JammingTorchEnv

    short = cfg.with_overrides({"world.episode_steps": 3})
    for mode, want_term in (("truncate", False), ("terminate", True)):
        env = JammingParallelEnv(short, seed=0, time_limit=mode)
        env.reset()
        for _ in range(3):
            _, _, term, trunc, _ = env.step({a: np.zeros(1, np.float32) for a in env.agents})
        assert set(term.values()) == {want_term} and set(trunc.values()) == {not want_term}
        tenv = JammingTorchEnv(short, 2, seed=0, time_limit=mode)
        td = tenv.reset()
        for _ in range(3):
            td.set(("agents", "action"), torch.zeros(2, 2, 1))
            out = tenv.step(td)["next"]
            td = out
        assert out["terminated"].all() == want_term and out["truncated"].all() == (not want_term)
        assert out["done"].all()
    with pytest.raises(ValueError, match="time_limit"):
        JammingParallelEnv(short, time_limit="stop")
