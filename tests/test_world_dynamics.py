"""Tests of the batched jamming world over many steps (jam_sim.world; SPEC.md sections 1-3): the
statistics of adversary motion, determinism (seeds, batches equal single runs), bearing noise, and
JamMetrics. The hand-computed cases of a single step are tests/test_world.py.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from jam_sim.angles import wrap
from jam_sim.config import load_scenario
from jam_sim.metrics import JamMetrics
from jam_sim.world import (
    ACTION_LEFT,
    ACTION_RIGHT,
    ACTION_STRAIGHT,
    KIND_AIM,
    KIND_RANDOM,
    KIND_REPEAT,
    BatchedWorld,
    _aim_action,
)


# --------------------------------------------------------------------------------------------
# adversary motion statistics
# --------------------------------------------------------------------------------------------
def py_aim_action(px, py, h, tx, ty, turn):
    want = math.atan2(ty - py, tx - px)
    errs = [abs(float(wrap(h + d - want))) for d in (0.0, turn, -turn)]
    best = min(errs)
    return [a for a in range(3) if errs[a] <= best + 1e-12]  # the set of (near-)optimal actions


def run_motion(cfg, E=64, T=400, seed0=1000):
    """Step E envs T steps checking per-step motion invariants; return decision statistics."""
    world = BatchedWorld(cfg, E)
    world.reset(np.arange(seed0, seed0 + E))
    w = cfg.world
    turn = math.radians(w.turn_angle_deg)
    L, size, u = w.step_length, w.region_size, w.follow_distance
    dturn = np.array([0.0, turn, -turn])
    rng = np.random.default_rng(0)
    kinds, actions = [], []
    n_aim_checked = 0
    n_free = 0
    for _ in range(T):
        pos0, h0, prev0 = world.pos.copy(), world.heading.copy(), world.prev_action.copy()
        r = world.step(rng.normal(0, 0.2, size=(E, world.W)))
        k, a = r.decision_kinds.astype(int), r.adversary_actions.astype(int)
        assert set(np.unique(k)) <= {KIND_REPEAT, KIND_AIM, KIND_RANDOM}
        assert set(np.unique(a)) <= {ACTION_STRAIGHT, ACTION_LEFT, ACTION_RIGHT}
        # repeat: the previous action
        rep = k == KIND_REPEAT
        np.testing.assert_array_equal(a[rep], prev0[rep])
        # the leader never aims
        assert not np.any(k[:, 0] == KIND_AIM)
        # aim: independent recomputation from the pre-step state
        for e, i in zip(*np.nonzero(k == KIND_AIM)):
            tx = pos0[e, 0, 0] - u * math.cos(h0[e, 0])
            ty = pos0[e, 0, 1] - u * math.sin(h0[e, 0])
            assert a[e, i] in py_aim_action(pos0[e, i, 0], pos0[e, i, 1], h0[e, i], tx, ty, turn)
            n_aim_checked += 1
        # heading changes by exactly 0 / +turn / -turn (wrapped) according to the action
        h_exp = wrap(h0 + dturn[a])
        np.testing.assert_allclose(wrap(world.heading - h_exp), 0.0, atol=1e-12)
        assert np.all((world.heading > -math.pi) & (world.heading <= math.pi))
        # motion: step_length along the new heading, clipped to the region
        raw = pos0 + L * np.stack([np.cos(world.heading), np.sin(world.heading)], axis=-1)
        np.testing.assert_allclose(world.pos, np.clip(raw, 0.0, size), atol=1e-12)
        assert np.all((world.pos >= 0.0) & (world.pos <= size))
        inside = np.all((raw >= 0.0) & (raw <= size), axis=-1)
        step = np.linalg.norm(world.pos - pos0, axis=-1)
        np.testing.assert_allclose(step[inside], L, rtol=1e-9)
        assert np.all(step <= L + 1e-12)
        np.testing.assert_array_equal(world.prev_action, a)
        kinds.append(k)
        actions.append(a)
        n_free += inside.size - inside.sum()
    return np.array(kinds), np.array(actions), n_aim_checked, n_free


def within_sigma(count, n, p, nsig=4.0):
    return abs(count / n - p) <= nsig * math.sqrt(p * (1 - p) / n)


@pytest.mark.parametrize("v, xi, preset", [(0.5, 0.05, "paper_2v2"), (0.8, 0.5, "paper_2v4")])
def test_motion_statistics(v, xi, preset):
    cfg = load_scenario(preset, overrides={"world.repeat_prob": v, "world.follower_aim_prob": xi})
    kinds, actions, n_aim_checked, n_clipped = run_motion(cfg)
    n = kinds.size
    n_rep = int((kinds == KIND_REPEAT).sum())
    assert within_sigma(n_rep, n, v), (n_rep / n, v)
    # leader: repeat fraction v as well, never aims
    lead = kinds[:, :, 0]
    assert within_sigma(int((lead == KIND_REPEAT).sum()), lead.size, v)
    assert not np.any(lead == KIND_AIM)
    # among non-repeat follower decisions the aim fraction is xi
    fol = kinds[:, :, 1:]
    free = fol[fol != KIND_REPEAT]
    n_aim = int((free == KIND_AIM).sum())
    assert within_sigma(n_aim, free.size, xi), (n_aim / free.size, xi)
    assert n_aim_checked == n_aim and n_aim > 100
    # random actions are uniform over the three
    ra = actions[kinds == KIND_RANDOM]
    counts = np.bincount(ra, minlength=3)
    for c in counts:
        assert within_sigma(int(c), ra.size, 1 / 3), counts
    assert n_clipped > 0  # some steps did hit the region boundary


def test_aim_kernel_matches_python_on_random_cases():
    rng = np.random.default_rng(11)
    turn = math.radians(10)
    counts = np.zeros(3, dtype=int)
    for _ in range(3000):
        px, py, tx, ty = rng.uniform(0, 100, 4)
        h = rng.uniform(-math.pi, math.pi)
        a = _aim_action(px, py, h, tx, ty, turn)
        assert a in py_aim_action(px, py, h, tx, ty, turn)
        counts[a] += 1
    assert counts[0] > 40 and counts[1] > 1000 and counts[2] > 1000  # straight: target within +-5 deg
    # hand cases: target straight ahead -> straight; to the left -> left; to the right -> right
    assert _aim_action(0.0, 0.0, 0.0, 10.0, 0.0, turn) == ACTION_STRAIGHT
    assert _aim_action(0.0, 0.0, 0.0, 0.0, 10.0, turn) == ACTION_LEFT
    assert _aim_action(0.0, 0.0, 0.0, 0.0, -10.0, turn) == ACTION_RIGHT
    assert _aim_action(0.0, 0.0, math.pi, -10.0, -3.0, turn) == ACTION_LEFT  # across the seam
    assert _aim_action(0.0, 0.0, math.pi, -10.0, 3.0, turn) == ACTION_RIGHT


def test_repeat_prob_extremes():
    for v in (0.0, 1.0):
        cfg = load_scenario("paper_2v2", overrides={"world.repeat_prob": v})
        kinds, actions, _, _ = run_motion(cfg, E=8, T=50)
        if v == 1.0:
            assert np.all(kinds == KIND_REPEAT) and np.all(actions == ACTION_STRAIGHT)
        else:
            assert not np.any(kinds == KIND_REPEAT)


def test_follower_always_aims_with_xi_one():
    cfg = load_scenario("paper_2v3", overrides={"world.repeat_prob": 0.0, "world.follower_aim_prob": 1.0})
    kinds, _, n_aim_checked, _ = run_motion(cfg, E=8, T=100)
    assert np.all(kinds[:, :, 1:] == KIND_AIM) and np.all(kinds[:, :, 0] == KIND_RANDOM)
    assert n_aim_checked == 8 * 100 * 2


# --------------------------------------------------------------------------------------------
# determinism
# --------------------------------------------------------------------------------------------
def _trajectory(cfg, seeds, actions):
    world = BatchedWorld(cfg, len(seeds))
    obs = [world.reset(seeds).copy()]
    pos, hd, rew, jam, kinds = [world.pos.copy()], [world.heading.copy()], [], [], []
    for d in actions:
        r = world.step(d)
        obs.append(r.bearings.copy())
        pos.append(world.pos.copy())
        hd.append(world.heading.copy())
        rew.append(r.rewards.copy())
        jam.append(r.jammed.copy())
        kinds.append(r.decision_kinds.copy())
    return {k: np.array(v) for k, v in
            dict(obs=obs, pos=pos, heading=hd, rewards=rew, jammed=jam, kinds=kinds).items()}


def test_same_seed_same_trajectory_different_seed_differs():
    cfg = load_scenario("paper_2v2")  # noise on, v = 0.5
    T = cfg.world.episode_steps
    acts = np.random.default_rng(5).normal(0, 0.3, size=(T, 1, 2))
    a = _trajectory(cfg, [42], acts)
    b = _trajectory(cfg, [42], acts)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    c = _trajectory(cfg, [43], acts)
    assert not np.array_equal(a["heading"][0], c["heading"][0])
    assert not np.array_equal(a["pos"], c["pos"])
    assert not np.array_equal(a["obs"], c["obs"])
    assert not np.array_equal(a["kinds"], c["kinds"])


def test_reset_restarts_the_same_episode():
    cfg = load_scenario("paper_2v2")
    acts = np.random.default_rng(1).normal(0, 0.3, size=(50, 1, 2))
    world = BatchedWorld(cfg, 1)
    world.reset(9)
    for d in acts:
        world.step(d)
    p1 = world.pos.copy()
    world.reset(9)
    for d in acts:
        world.step(d)
    np.testing.assert_array_equal(world.pos, p1)


def test_batch_equals_single_runs():
    cfg = load_scenario("paper_2v3")
    seeds = [3, 17, 17, 123456, 2**40]
    T = 200
    acts = np.random.default_rng(8).normal(0, 0.3, size=(T, 5, 2))
    acts[::7, 2, 1] = np.nan
    batch = _trajectory(cfg, seeds, acts)
    for e, s in enumerate(seeds):
        single = _trajectory(cfg, [s], acts[:, e:e + 1])
        for k in batch:
            np.testing.assert_array_equal(batch[k][:, e], single[k][:, 0], err_msg=f"{k} env {e}")
    # envs 1 and 2 share a seed but not their actions: same adversaries, different beams/rewards
    np.testing.assert_array_equal(batch["pos"][:, 1], batch["pos"][:, 2])
    assert not np.array_equal(batch["rewards"][:, 1], batch["rewards"][:, 2])


# --------------------------------------------------------------------------------------------
# bearing noise
# --------------------------------------------------------------------------------------------
def test_bearing_noise_statistics():
    std = 0.1
    cfg = load_scenario("paper_2v4", overrides={"sensing.bearing_noise_std": std})
    E, T = 500, 40
    world = BatchedWorld(cfg, E)
    obs = world.reset(np.arange(E))
    errs = [wrap(obs - world.true_bearings())]
    for _ in range(T):
        r = world.step(np.zeros((E, 2)))
        errs.append(wrap(r.bearings - world.true_bearings()))
    x = np.concatenate([e.ravel() for e in errs])
    n = x.size
    assert n == 500 * 41 * 2 * 4
    assert abs(x.mean()) < 4 * std / math.sqrt(n)
    assert abs(x.std() - std) < 4 * std / math.sqrt(2 * n)
    # Gaussian shape: 1, 2, 3 sigma coverage and kurtosis
    for k, p in ((1, 0.6826894921), (2, 0.9544997361), (3, 0.9973002039)):
        frac = np.mean(np.abs(x) <= k * std)
        assert abs(frac - p) < 4 * math.sqrt(p * (1 - p) / n), (k, frac)
    kurt = np.mean(x**4) / np.mean(x**2) ** 2
    assert abs(kurt - 3.0) < 0.05
    assert np.all((x > -math.pi) & (x <= math.pi))
    # independent across jammers, adversaries and time
    e0 = np.stack(errs)  # (T+1, E, W, M)
    c = np.corrcoef(e0[:, :, 0, 0].ravel(), e0[:, :, 1, 0].ravel())[0, 1]
    assert abs(c) < 0.02
    c = np.corrcoef(e0[:-1, :, 0, 1].ravel(), e0[1:, :, 0, 1].ravel())[0, 1]
    assert abs(c) < 0.02


def test_noise_does_not_change_world_or_jam_flags():
    noisy = load_scenario("paper_2v2", overrides={"sensing.bearing_noise_std": 0.3})
    clean = load_scenario("paper_2v2", overrides={"sensing.bearing_noise_std": 0.0})
    acts = np.random.default_rng(2).normal(0, 0.3, size=(100, 4, 2))
    a, b = _trajectory(noisy, [0, 1, 2, 3], acts), _trajectory(clean, [0, 1, 2, 3], acts)
    np.testing.assert_array_equal(a["pos"], b["pos"])
    np.testing.assert_array_equal(a["jammed"], b["jammed"])  # jam uses true bearings
    np.testing.assert_array_equal(a["rewards"], b["rewards"])
    assert not np.array_equal(a["obs"], b["obs"])


def test_observed_bearings_wrap_near_seam():
    # an adversary behind a custom jammer (body bearing ~ pi) with noise: observations wrap into
    # (-pi, pi] and are spread on both sides of the seam
    cfg = load_scenario(
        "paper_2v2",
        overrides={"sensing.bearing_noise_std": 0.1, "world.jammers": [{"position": [60.0, 60.0], "facing": 0.0}]},
    )
    world = BatchedWorld(cfg, 2000)
    world.reset(np.arange(2000))  # leader starts at (50, 60): exactly behind the jammer
    obs = world.observe()[:, 0, 0]
    assert np.all(world.true_bearings()[:, 0, 0] == math.pi)
    assert np.all((obs > -math.pi) & (obs <= math.pi))
    assert 0.4 < np.mean(obs > 0) < 0.6
    assert np.std(wrap(obs - math.pi)) == pytest.approx(0.1, rel=0.1)


# --------------------------------------------------------------------------------------------
# metrics
# --------------------------------------------------------------------------------------------
def test_jam_metrics_hand_case():
    m = JamMetrics(num_adversaries=3)
    m.add_step(np.array([[True, True, False], [False, False, False]]), np.array([[2.0, -3.0], [-3.0, -3.0]]))
    m.add_step(np.array([[True, True, True], [True, False, True]]), np.array([[3.0, 1.0], [2.0, 2.0]]))
    # 4 env-steps: leader jammed in 3; follower fractions 0.5, 0, 1, 0.5; all jammed in 1
    assert m.steps == 4 and m.leader_jammed == 3 and m.all_jammed == 1
    assert m.follower_jammed == pytest.approx(2.0)
    assert m.reward_total == pytest.approx(1.0)
    m.end_episodes([10.0, -4.0])
    m.end_episodes(7.0)
    s = m.summary()
    assert s["leader_jammed_pct"] == pytest.approx(75.0)
    assert s["follower_jammed_pct"] == pytest.approx(50.0)
    assert s["all_jammed_pct"] == pytest.approx(25.0)
    assert s["mean_episode_reward"] == pytest.approx(13.0 / 3)
    assert s["steps"] == 4 and s["episodes"] == 3


def test_jam_metrics_single_adversary_and_empty():
    m = JamMetrics(num_adversaries=1)
    s = m.summary()
    assert math.isnan(s["mean_episode_reward"]) and math.isnan(s["follower_jammed_pct"])
    m.add_step(np.array([[True], [False]]), np.array([[1.0], [-1.0]]))
    s = m.summary()
    assert s["leader_jammed_pct"] == 50.0 and s["all_jammed_pct"] == 50.0
    assert math.isnan(s["follower_jammed_pct"])


def test_jam_metrics_from_world_run():
    cfg = load_scenario("paper_2v2", overrides={"world.episode_steps": 60})
    E = 4
    world = BatchedWorld(cfg, E)
    world.reset(np.arange(E))
    m = JamMetrics(cfg.num_adversaries)
    rng = np.random.default_rng(4)
    flags, ep = [], np.zeros(E)
    done = np.zeros(E, dtype=bool)
    while not done.all():
        r = world.step(rng.normal(0, 0.3, size=(E, 2)))
        m.add_step(r.jammed_any, r.rewards)
        flags.append(r.jammed_any.copy())
        ep += r.rewards.sum(axis=1)
        done = r.done
    m.end_episodes(ep)
    f = np.array(flags)  # (T, E, M)
    s = m.summary()
    assert s["steps"] == 60 * E and s["episodes"] == E
    assert s["leader_jammed_pct"] == pytest.approx(100 * f[:, :, 0].mean())
    assert s["follower_jammed_pct"] == pytest.approx(100 * f[:, :, 1].mean())
    assert s["all_jammed_pct"] == pytest.approx(100 * f.all(axis=2).mean())
    assert s["mean_episode_reward"] == pytest.approx(ep.mean())
    assert m.reward_total == pytest.approx(ep.sum())  # what add_step summed, step by step
