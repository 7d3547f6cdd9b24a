"""Shared actor, action application, the decentralized team, and the PettingZoo environment."""
import math

import numpy as np
import pytest
import torch

from jam_agent.acting import PolicyRunner, apply_action
from jam_agent.actor import Actor
from jam_agent.team import JammerTeam, make_actor
from jam_sim.world import BatchedWorld
from jam_agent.episodes import run_episode_batch
from jam_sim.config import load_scenario


def test_actor_gaussian_head(cfg):
    actor = make_actor(cfg, seed=0)
    x = torch.randn(7, actor.input_dim)
    mean, std = actor(x)
    assert mean.shape == (7,) and std.shape == (7,) and bool((std > 0).all())
    a = torch.randn(7)
    logp, ent = actor.log_prob(x, a)
    ref = torch.distributions.Normal(mean, std)
    assert torch.allclose(logp, ref.log_prob(a), atol=1e-5)
    assert torch.allclose(ent, ref.entropy(), atol=1e-5)


@pytest.mark.parametrize("log_std_mode", ["state", "parameter"])
def test_mean_std_is_the_forward_pass_std_averaged(cfg, log_std_mode):
    actor = make_actor(cfg.with_overrides({"policy.log_std_mode": log_std_mode, "policy.log_std_init": -1.5}), 0)
    x = torch.randn(64, actor.input_dim)
    with torch.no_grad():
        std = actor(x)[1]
        assert actor.mean_std(x) == pytest.approx(float(std.mean()), rel=1e-6)
    if log_std_mode == "parameter":
        assert actor.mean_std(x) == pytest.approx(math.exp(-1.5), rel=1e-6)
        with torch.no_grad():
            actor.log_std.fill_(3.0)  # above log_std_max: clamped as in the forward pass
        assert actor.mean_std(x) == pytest.approx(math.exp(cfg.policy.log_std_max), rel=1e-6)


def test_actor_layers_follow_table_ii(cfg):
    actor = make_actor(cfg)
    linears = [m for m in actor.body if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(5, 128), (128, 128), (128, 2)]


def test_same_seed_same_weights_and_global_rng_untouched(cfg):
    torch.manual_seed(99)
    before = torch.rand(1)
    torch.manual_seed(99)
    a, b = make_actor(cfg, 3), make_actor(cfg, 3)
    assert torch.rand(1) == before  # building actors does not consume torch's global generator
    for pa, pb in zip(a.parameters(), b.parameters()):
        assert torch.equal(pa, pb)
    c = make_actor(cfg, 4)
    assert not torch.equal(next(a.parameters()), next(c.parameters()))


def test_deterministic_mode_returns_the_mean(cfg):
    actor = make_actor(cfg, 0)
    x = np.random.default_rng(0).normal(size=(4, actor.input_dim)).astype(np.float32)
    det, sto = PolicyRunner(actor, 4, deterministic=True), PolicyRunner(actor, 4)
    det.reset(np.arange(4, dtype=np.uint64))
    sto.reset(np.arange(4, dtype=np.uint64))
    a_det, lp_det, mean, std = det.act(x)
    a_sto, lp_sto, _, _ = sto.act(x)
    assert np.allclose(a_det, mean)
    assert not np.allclose(a_sto, mean)
    assert np.allclose(lp_det, -np.log(std) - 0.5 * math.log(2 * math.pi))
    # stochastic log-probabilities agree with torch's Normal
    ref = torch.distributions.Normal(torch.tensor(mean), torch.tensor(std)).log_prob(torch.tensor(a_sto))
    assert np.allclose(lp_sto, ref.numpy(), atol=1e-6)


def test_stochastic_actions_have_the_policy_std(cfg):
    actor = make_actor(cfg, 0)
    runner = PolicyRunner(actor, 1)
    runner.reset([5])
    x = np.zeros((1, actor.input_dim), dtype=np.float32)
    acts = np.array([runner.act(x)[0][0] for _ in range(4000)])
    _, _, mean, std = runner.act(x)
    assert abs(acts.mean() - mean[0]) < 4 * std[0] / math.sqrt(4000)
    assert abs(acts.std() / std[0] - 1) < 0.05


def test_apply_action_matches_world(cfg):
    world = BatchedWorld(cfg.with_overrides({"beam.max_slew_deg": 20}), 1)
    world.reset([0])
    g = np.random.default_rng(2)
    beam = world.beams.copy()
    for _ in range(50):
        a = g.normal(0, 1.5, (1, 2))
        a[0, 1] = np.nan if g.random() < 0.2 else a[0, 1]
        expected = apply_action(beam, a, math.radians(20))
        world.step(a)
        assert np.array_equal(world.beams, expected)
        assert np.all(np.abs(world.beams) <= math.pi / 2)
        beam = world.beams.copy()


def test_team_rejects_actor_of_wrong_size(cfg):
    wrong = Actor(7, cfg.policy)
    with pytest.raises(ValueError, match="needs 5"):
        JammerTeam(cfg, wrong)


def test_team_is_decentralized(cfg):
    """Jammer 1's decisions do not change when jammer 0's inputs do (and jammer 0's do: the change
    reached the team)."""
    actor = make_actor(cfg, 1)
    g = np.random.default_rng(0)
    bearings = g.uniform(-1, 1, (30, 1, 2, 2))
    out = []
    for variant in range(2):
        team = JammerTeam(cfg, actor, num_envs=1)
        team.reset([8])
        acts = []
        for t in range(30):
            b = bearings[t].copy()
            if variant:
                b[0, 0] = g.uniform(-1, 1, 2)  # perturb only jammer 0's view
            acts.append(team.decide(b, np.zeros((1, 2))).actions[0].copy())
        out.append(np.array(acts))
    assert np.array_equal(out[0][:, 1], out[1][:, 1])
    assert not np.allclose(out[0][:, 0], out[1][:, 0])


def test_one_jammer_team_equals_its_slot_in_the_full_team(cfg):
    """An agent process (team of its own jammer) decides exactly as the in-process batch does."""
    actor = make_actor(cfg, 2)
    full, solo = JammerTeam(cfg, actor, 1), JammerTeam(cfg, actor, 1, jammer_ids=[1])
    full.reset([21])
    solo.reset([21])
    g = np.random.default_rng(1)
    for _ in range(25):
        b, beams = g.uniform(-2, 2, (1, 2, 2)), g.uniform(-1, 1, (1, 2))
        d_full = full.decide(b, beams)
        d_solo = solo.decide(b[:, 1:], beams[:, 1:])
        assert d_full.actions[0, 1] == d_solo.actions[0, 0]
        assert np.array_equal(d_full.inputs[0, 1], d_solo.inputs[0, 0])


def test_rollout_batch_equals_single_runs(cfg):
    short = cfg.with_overrides({"world.episode_steps": 60})
    actor = make_actor(short, 0)
    _, tb = run_episode_batch(short, JammerTeam(short, actor, 3), [5, 6, 7], record=True)
    for e, s in enumerate([5, 6, 7]):
        _, t1 = run_episode_batch(short, JammerTeam(short, actor, 1), [s], record=True)
        for k, v in t1.stacked().items():
            assert np.array_equal(v[:, 0], tb.stacked()[k][:, e]), k


def test_rollout_is_deterministic(cfg):
    short = cfg.with_overrides({"world.episode_steps": 50})
    runs = [run_episode_batch(short, JammerTeam(short, make_actor(short, 0), 2), [1, 2], record=True)[1].stacked()
            for _ in range(2)]
    for k in runs[0]:
        assert np.array_equal(runs[0][k], runs[1][k]), k
    other = run_episode_batch(short, JammerTeam(short, make_actor(short, 0), 2), [3, 4], record=True)[1].stacked()
    assert not np.array_equal(runs[0]["positions"], other["positions"])


def test_frozen_forward_matches_torch_and_is_batch_independent(cfg):
    actor = make_actor(cfg, 5)
    x = np.random.default_rng(4).normal(size=(300, actor.input_dim)).astype(np.float32)
    runner = PolicyRunner(actor, 300)
    mean, std = runner.forward(x)
    with torch.no_grad():
        tm, ts = actor(torch.from_numpy(x))
    assert np.allclose(mean, tm.numpy(), atol=1e-5) and np.allclose(std, ts.numpy(), rtol=1e-5)
    for b in (0, 17, 299):
        m1, s1 = PolicyRunner(actor, 1).forward(x[b:b + 1])
        assert m1[0] == mean[b] and s1[0] == std[b]


@pytest.mark.parametrize("recipe", ["paper", "best"])  # a state-dependent log-std; a parameter one with input normalization
def test_an_agent_acts_from_the_file_exactly_as_the_trainers_actor(tmp_path, recipe):
    """load_acting_policy (the agents', no torch) and load_policy (the trainer's torch Actor) read one
    file into the same actor: the same version, and bit-identical actions of one team each. A file
    whose weights do not fit its metadata is refused by both."""
    import torch
    from safetensors.torch import load_file, save_file

    from jam_agent.checkpoint import CheckpointError, load_acting_policy, load_policy, read_metadata, save_policy
    from jam_agent.team import JammerTeam, make_actor

    cfg = load_scenario("paper_2v2", recipe=recipe)
    actor = make_actor(cfg, 3)
    if actor.norm is not None:  # statistics other than the identity
        actor.norm.mean.copy_(torch.linspace(-1, 1, actor.input_dim))
        actor.norm.std.copy_(torch.linspace(0.5, 2, actor.input_dim))
    path = tmp_path / "p.safetensors"
    save_policy(path, actor, cfg)
    acting, trained = load_acting_policy(path, cfg), load_policy(path, cfg)
    assert acting.version == trained.version and acting.actor.input_format == trained.actor.input_format
    teams = [JammerTeam(cfg, a, 3) for a in (acting.actor, trained.actor)]
    rng = np.random.default_rng(0)
    for team in teams:
        team.reset([5, 6, 7])
    for _ in range(20):
        bearings, beams = rng.uniform(-3, 3, (3, 2, 2)), rng.uniform(-1.5, 1.5, (3, 2))
        a, b = (team.decide(bearings, beams) for team in teams)
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.log_probs, b.log_probs)
    tensors = load_file(str(path))
    tensors["actor.body.0.weight"] = tensors["actor.body.0.weight"][:, :-1].contiguous()  # one input short
    save_file(tensors, str(tmp_path / "short.safetensors"), metadata=read_metadata(path))
    for load in (load_acting_policy, load_policy):
        with pytest.raises(CheckpointError, match="do not match the metadata"):
            load(tmp_path / "short.safetensors", cfg)


def test_an_agent_with_a_policy_file_never_imports_torch():
    """The agent node and its core acting with a policy file import no torch (about 1.6 s of every
    agent's start-up and 300 MB of its memory); only the untrained fallback actor needs it."""
    import subprocess
    import sys

    code = ("import sys; import jam_agent.agent_node; from jam_agent.agent_core import AgentCore; "
            "from jam_agent.policies import default_policy_path; from jam_sim.config import load_scenario; "
            "import numpy as np; from jam_contract import records; cfg = load_scenario('paper_2v2'); "
            "core = AgentCore(cfg, 0, 0); core.load(str(default_policy_path(cfg)), immediate=True); core.warm_up(); "
            "core.decide(records.Observation(0, 0, 0, 0.0, np.zeros(2), 0.1, 1)); "
            "sys.exit(3 if 'torch' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
