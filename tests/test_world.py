"""Tests of the batched jamming world, one step at a time (jam_sim.world; SPEC.md sections 1-3): reset, the
jam condition and rewards, beam actions, frames. Many steps (motion, determinism, noise, metrics):
tests/test_world_dynamics.py.

Hand-computed cases put the world in a known state after reset() by writing pos / heading /
prev_action / beams directly, with repeat_prob = 1 (every adversary repeats its previous action,
"straight") so that one step moves each adversary by exactly step_length along its heading.
Heading 0 moves along +x exactly (cos 0 = 1, sin 0 = 0), which keeps positions exact floats.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from jam_sim.angles import wrap
from jam_sim.config import load_scenario
from jam_sim.world import (
    ACTION_STRAIGHT,
    BEAM_LIMIT,
    BatchedWorld,
    Geometry,
)

HALF_PI = math.pi / 2


def scenario(name="paper_2v2", **overrides):
    """A scenario with exact bearings and deterministic straight motion unless overridden."""
    ov = {"sensing.bearing_noise_std": 0.0, "world.repeat_prob": 1.0}
    ov.update({k.replace("__", "."): v for k, v in overrides.items()})
    return load_scenario(name, overrides=ov)


def placed(cfg, landing, headings=None, beams=None, seed=0):
    """A one-env world whose adversaries will land on `landing` (M, 2) after one straight step.

    With headings None every adversary heads along +x (exact motion); `landing` is where it is
    after the step. `beams` (W,) are body-frame beam angles in force before the step.
    """
    world = BatchedWorld(cfg, 1)
    world.reset(seed)
    landing = np.asarray(landing, dtype=float)
    M = landing.shape[0]
    h = np.zeros(M) if headings is None else np.asarray(headings, dtype=float)
    world.pos[0] = landing - cfg.world.step_length * np.stack([np.cos(h), np.sin(h)], axis=1)
    world.heading[0] = h
    world.prev_action[:] = ACTION_STRAIGHT
    if beams is not None:
        world.beams[0] = beams
    return world


def ref_jammed(cfg, adv_pos, world_beams):
    """Paper eq. 1 in the world frame, pure Python: (W, M) bool."""
    hw = math.radians(cfg.beam.beamwidth_deg) / 2
    out = np.zeros((len(cfg.world.jammers), len(adv_pos)), dtype=bool)
    for w, jam in enumerate(cfg.world.jammers):
        qx, qy = jam.position
        for i, (ax, ay) in enumerate(adv_pos):
            off = float(wrap(math.atan2(ay - qy, ax - qx) - world_beams[w]))
            out[w, i] = abs(off) <= hw
    return out


def ref_offsets(cfg, adv_pos, world_beams):
    W, M = len(cfg.world.jammers), len(adv_pos)
    out = np.zeros((W, M))
    for w, jam in enumerate(cfg.world.jammers):
        qx, qy = jam.position
        for i, (ax, ay) in enumerate(adv_pos):
            out[w, i] = float(wrap(math.atan2(ay - qy, ax - qx) - world_beams[w]))
    return out


# --------------------------------------------------------------------------------------------
# reset and shapes
# --------------------------------------------------------------------------------------------
def test_reset_state_and_shapes():
    cfg = load_scenario("paper_2v4")
    world = BatchedWorld(cfg, 3)
    obs = world.reset([1, 2, 3])
    assert obs.shape == (3, 2, 4)
    np.testing.assert_array_equal(world.pos[0], [[50, 60], [50, 40], [50, 30], [50, 20]])
    assert np.all(world.pos == world.pos[0])
    assert np.all(world.beams == 0.0) and np.all(world.t == 0)
    assert np.all(world.prev_action == ACTION_STRAIGHT)
    assert np.all((world.heading > -math.pi) & (world.heading <= math.pi))
    assert len(np.unique(world.heading)) == 12  # independent initial headings per env / adversary
    r = world.step(np.zeros((3, 2)))
    assert r.bearings.shape == (3, 2, 4) and r.jammed.shape == (3, 2, 4)
    assert r.jammed_any.shape == (3, 4) and r.rewards.shape == (3, 2) and r.beams.shape == (3, 2)
    assert r.done.shape == (3,) and r.adversary_actions.shape == (3, 4) and r.decision_kinds.shape == (3, 4)
    assert np.all(world.t == 1)
    with pytest.raises(ValueError):
        world.step(np.zeros((3, 3)))
    with pytest.raises(ValueError):
        BatchedWorld(cfg, 0)
    with pytest.raises(ValueError, match=r"one seed per environment \(3\) or one for all, got 2"):
        world.reset([1, 2])  # it was numpy's broadcast error
    assert world.reset(7).shape == (3, 2, 4) and np.all(world.seeds == 7)


def test_followers_start_spaced_below_the_first_down_to_the_region_s_edge():
    # one further down is refused by the configuration (test_config), no longer clipped onto the edge
    cfg = load_scenario("paper_2v4", overrides={"world.follower_start": [50.0, 20.0]})
    world = BatchedWorld(cfg, 1)
    world.reset(0)
    np.testing.assert_array_equal(world.pos[0], [[50, 60], [50, 20], [50, 10], [50, 0]])


def test_done_after_episode_steps():
    cfg = load_scenario("paper_2v2", overrides={"world.episode_steps": 5})
    world = BatchedWorld(cfg, 2)
    world.reset([0, 1])
    dones = [world.step(np.zeros((2, 2))).done.copy() for _ in range(5)]
    assert [bool(d.any()) for d in dones] == [False] * 4 + [True]
    assert dones[-1].all()


def test_initial_beams_point_at_each_other():
    cfg = scenario()
    world = BatchedWorld(cfg, 1)
    world.reset(0)
    np.testing.assert_allclose(world.geometry.beam_world_angle(world.beams[0]), [0.0, math.pi])


# --------------------------------------------------------------------------------------------
# jam condition, hand-computed
# --------------------------------------------------------------------------------------------
def test_adversary_straight_ahead_is_jammed_by_both():
    cfg = scenario()
    # leader lands at (50, 50), on the line between the jammers; follower at (51, 90): bearing
    # atan2(40, 51) = 38 deg from jammer_0, 35 deg from jammer_1 - outside both 15 deg half-beams.
    world = placed(cfg, [[50.0, 50.0], [51.0, 90.0]])
    r = world.step(np.zeros((1, 2)))
    np.testing.assert_array_equal(world.pos[0], [[50.0, 50.0], [51.0, 90.0]])
    tb = world.true_bearings()[0]
    assert tb[0, 0] == 0.0 and tb[1, 0] == 0.0
    assert tb[0, 1] == pytest.approx(math.atan2(40, 51), abs=1e-12)
    assert tb[1, 1] == pytest.approx(-math.atan2(40, 49), abs=1e-12)  # north is jammer_1's right
    np.testing.assert_array_equal(r.jammed[0], [[True, False], [True, False]])
    np.testing.assert_array_equal(r.jammed_any[0], [True, False])
    np.testing.assert_array_equal(r.rewards[0], [1.0, 1.0])  # both jammers count the leader
    np.testing.assert_array_equal(r.bearings, world.true_bearings())  # noise 0: exact


def test_two_jammers_same_adversary_team_mode():
    cfg = scenario(reward__mode="team")
    world = placed(cfg, [[50.0, 50.0], [51.0, 90.0]])
    r = world.step(np.zeros((1, 2)))
    np.testing.assert_array_equal(r.jammed[0], [[True, False], [True, False]])
    np.testing.assert_array_equal(r.jammed_any[0], [True, False])
    np.testing.assert_array_equal(r.rewards[0], [1.0, 1.0])  # counted once, not twice


@pytest.mark.parametrize(
    "mode, beams, expect_jammed, expect_rewards",
    [
        # both adversaries in front of jammer_0 (bearings 0 and atan(2/60) = 1.9 deg); jammer_1
        # turned away by 1 rad sees neither.
        ("individual", [0.0, 1.0], [[True, True], [False, False]], [2.0, -2.0]),
        ("team", [0.0, 1.0], [[True, True], [False, False]], [2.0, 2.0]),
        # jammer_0 turned to +1 rad sees none; jammer_1 (beam 0) sees both
        ("individual", [1.0, 0.0], [[False, False], [True, True]], [-2.0, 2.0]),
        # both turned away: nobody jammed, -M for everybody in both modes
        ("individual", [1.0, -1.0], [[False, False], [False, False]], [-2.0, -2.0]),
        ("team", [1.0, -1.0], [[False, False], [False, False]], [-2.0, -2.0]),
        # jammer_1 beam -0.30: offset to the follower -0.050 + 0.30 = 0.25 < 0.2618 (jammed), to the
        # leader 0.30 (not jammed): each jammer's own count differs
        ("individual", [0.0, -0.30], [[True, True], [False, True]], [2.0, 1.0]),
        ("team", [0.0, -0.30], [[True, True], [False, True]], [2.0, 2.0]),
    ],
)
def test_reward_values(mode, beams, expect_jammed, expect_rewards):
    cfg = scenario(reward__mode=mode)
    # leader lands at (50, 50); follower at (60, 52): jammer_0 bearing atan(2/60) = 1.9 deg,
    # jammer_1 body bearing -atan(2/40) = -2.9 deg
    world = placed(cfg, [[50.0, 50.0], [60.0, 52.0]], beams=beams)
    r = world.step(np.zeros((1, 2)))
    ref = ref_jammed(cfg, world.pos[0], world.geometry.beam_world_angle(np.asarray(beams)))
    np.testing.assert_array_equal(ref, expect_jammed)  # the hand geometry is what we think
    np.testing.assert_array_equal(r.jammed[0], expect_jammed)
    np.testing.assert_array_equal(r.jammed_any[0], np.any(expect_jammed, axis=0))
    np.testing.assert_array_equal(r.rewards[0], expect_rewards)


@pytest.mark.parametrize("mode", ["individual", "team"])
def test_reward_is_minus_m_when_nobody_jammed(mode):
    cfg = scenario("paper_2v4", reward__mode=mode)
    world = placed(cfg, [[50, 95], [50, 90], [50, 85], [50, 80]], beams=[-1.0, 1.0])
    r = world.step(np.zeros((1, 2)))
    assert not r.jammed.any()
    np.testing.assert_array_equal(r.rewards[0], [-4.0, -4.0])


def test_reward_individual_vs_team_three_adversaries():
    # adversaries 0, 1 straight ahead of jammer_0 (on y = 50); adversary 2 far north.
    # jammer_0 beam 0 sees 0 and 1; jammer_1 beam 0 sees them too; adversary 2 is seen by nobody.
    for mode, expect in (("individual", [2.0, 2.0]), ("team", [2.0, 2.0])):
        cfg = scenario("paper_2v3", reward__mode=mode)
        world = placed(cfg, [[30, 50], [70, 50], [50, 99]])
        r = world.step(np.zeros((1, 2)))
        np.testing.assert_array_equal(r.jammed_any[0], [True, True, False])
        np.testing.assert_array_equal(r.rewards[0], expect)
    # jammer_1 turned to cover only adversary 2 -> individual [2, 1], team [3, 3]
    tb = math.atan2(49, -50)  # world angle from jammer_1 to (50, 99)
    b1 = float(wrap(tb - math.pi))  # jammer_1 body-frame beam
    assert abs(b1) < BEAM_LIMIT
    for mode, expect in (("individual", [2.0, 1.0]), ("team", [3.0, 3.0])):
        cfg = scenario("paper_2v3", reward__mode=mode)
        world = placed(cfg, [[30, 50], [70, 50], [50, 99]], beams=[0.0, b1])
        r = world.step(np.zeros((1, 2)))
        np.testing.assert_array_equal(r.jammed[0], [[True, True, False], [False, False, True]])
        np.testing.assert_array_equal(r.rewards[0], expect)


@pytest.mark.parametrize("side", [+1.0, -1.0])
def test_beam_edge_with_margin(side):
    cfg = scenario()
    hw = cfg.beam.half_width
    # leader exactly straight ahead of jammer_0 (bearing 0.0 exactly); beam just inside / outside
    for margin, inside in ((-1e-9, True), (+1e-9, False)):
        world = placed(cfg, [[50.0, 50.0], [50.0, 99.0]])
        r = world.step(np.array([[side * (hw + margin), 0.0]]))
        assert world.true_bearings()[0, 0, 0] == 0.0
        assert bool(r.jammed[0, 0, 0]) is inside, (side, margin)


def test_beam_edge_exact_180_degrees():
    # beamwidth 180: half width pi/2 == BEAM_LIMIT; the beam clipped to +pi/2 has its right edge
    # exactly on the body x axis, and every float here is exact: wrap(0 - pi/2) == -pi/2.
    cfg = scenario(beam__beamwidth_deg=180.0)
    assert cfg.beam.half_width == HALF_PI
    world = placed(cfg, [[50.0, 50.0], [50.0, 50.0 - 50e-9]])  # bearings 0 and -1e-9 from jammer_0
    r = world.step(np.array([[10.0, 0.0]]))
    assert r.beams[0, 0] == HALF_PI
    assert world.true_bearings()[0, 0, 0] == 0.0
    assert bool(r.jammed[0, 0, 0]) is True  # |offset| == beamwidth / 2: jammed
    assert bool(r.jammed[0, 0, 1]) is False  # 1e-9 rad beyond the edge: not jammed


def test_beam_edge_exact_30_degrees():
    # BUG (angles.wrap_scalar / world._step_kernel): an adversary exactly straight ahead (bearing
    # 0.0) with the beam set exactly to +half_width has |offset| == beamwidth/2 and is jammed by
    # SPEC ("<= beamwidth/2"), but wrap_scalar(0 - hw) = ((pi - hw) % 2pi) - pi rounds to
    # -(hw + 1.7e-16), so the kernel reports "not jammed". wrap_scalar is not the identity on
    # (-pi, pi]; returning `a` unchanged when -pi < a <= pi fixes it.
    cfg = scenario()
    hw = cfg.beam.half_width
    world = placed(cfg, [[50.0, 50.0], [50.0, 99.0]])
    r = world.step(np.array([[hw, -hw]]))
    assert r.beams[0, 0] == hw and r.beams[0, 1] == -hw
    assert world.true_bearings()[0, 0, 0] == 0.0 and world.true_bearings()[0, 1, 0] == 0.0
    np.testing.assert_array_equal(r.jammed[0, :, 0], [True, True])


def test_wrap_around_seam_ahead_of_jammer_1():
    # jammer_1 at (100, 50) faces pi: the leader exactly ahead has world angle +pi (or -pi), the
    # adversary 1 unit south of the line has world angle -pi + 0.02, 1 unit north +pi - 0.02.
    cfg = scenario("paper_2v3")
    world = placed(cfg, [[50.0, 50.0], [50.0, 49.0], [50.0, 51.0]], beams=[1.0, 0.0])
    r = world.step(np.zeros((1, 2)))
    tb = world.true_bearings()[0, 1]
    assert tb[0] == 0.0
    assert tb[1] == pytest.approx(math.atan(1 / 50), abs=1e-12)  # south is jammer_1's left
    assert tb[2] == pytest.approx(-math.atan(1 / 50), abs=1e-12)
    np.testing.assert_array_equal(r.jammed[0, 1], [True, True, True])
    np.testing.assert_array_equal(r.jammed[0, 0], [False, False, False])
    np.testing.assert_array_equal(r.rewards[0], [-3.0, 3.0])


def test_wrap_around_seam_custom_jammer():
    # A jammer at (60, 50) facing north with body beam pi/2 - 0.1: world beam angle pi - 0.1.
    # Adversary at (40, 49): world angle -pi + atan(1/20) = -pi + 0.05 -> offset wrap(0.15) = 0.15
    # (naively |(-pi + 0.05) - (pi - 0.1)| = 2pi - 0.15): jammed. (40, 44): offset 0.39 > 0.26: not.
    # (40, 53.5): world angle pi - 0.173: offset -0.073: jammed.
    cfg = scenario(
        "paper_2v3", world__jammers=[{"position": [60.0, 50.0], "facing": HALF_PI}]
    )
    beam = HALF_PI - 0.1
    world = placed(cfg, [[40.0, 49.0], [40.0, 44.0], [40.0, 53.5]], beams=[beam])
    r = world.step(np.zeros((1, 1)))
    off = ref_offsets(cfg, world.pos[0], [HALF_PI + beam])[0]
    np.testing.assert_allclose(off, [0.1 + math.atan(1 / 20), 0.1 + math.atan(6 / 20), 0.1 - math.atan(3.5 / 20)],
                               atol=1e-12)
    np.testing.assert_array_equal(r.jammed[0, 0], [True, False, True])
    np.testing.assert_array_equal(r.rewards[0], [2.0])


def test_wrap_around_body_seam_behind_jammer():
    # A jammer in mid-region facing +x with a 180 deg beam at +pi/2 covers body bearings [0, pi]:
    # an adversary just behind-left (body pi - 0.01) is jammed, just behind-right (-pi + 0.01) not.
    cfg = scenario(
        "paper_2v2", beam__beamwidth_deg=180.0, world__jammers=[{"position": [50.0, 50.0], "facing": 0.0}]
    )
    d = 20.0
    a, b = math.pi - 0.01, -math.pi + 0.01
    land = [[50 + d * math.cos(a), 50 + d * math.sin(a)], [50 + d * math.cos(b), 50 + d * math.sin(b)]]
    world = placed(cfg, land, beams=[HALF_PI])
    r = world.step(np.zeros((1, 1)))
    tb = world.true_bearings()[0, 0]
    assert tb[0] == pytest.approx(a, abs=1e-9) and tb[1] == pytest.approx(b, abs=1e-9)
    np.testing.assert_array_equal(r.jammed[0, 0], [True, False])


def test_jam_flags_match_paper_equation_on_random_states():
    # property test: random positions and beams, 3 jammers (one custom) in both frame conventions,
    # against the world-frame equation in pure Python (states within 1e-9 of an edge skipped).
    rng = np.random.default_rng(7)
    jammers = [
        {"position": [0.0, 50.0], "facing": 0.0},
        {"position": [100.0, 50.0], "facing": math.pi},
        {"position": [50.0, 100.0], "facing": -HALF_PI},
    ]
    for frame in ("body", "mirror"):
        cfg = scenario("paper_2v4", world__jammers=jammers, sensing__frame=frame)
        hw = cfg.beam.half_width
        world = BatchedWorld(cfg, 200)
        world.reset(np.arange(200))
        world.pos[:] = rng.uniform(0, 100, size=world.pos.shape)
        world.heading[:] = rng.uniform(-math.pi, math.pi, size=world.heading.shape)
        world.beams[:] = rng.uniform(-HALF_PI, HALF_PI, size=world.beams.shape)
        before = world.beams.copy()
        r = world.step(np.zeros((200, 3)))
        np.testing.assert_array_equal(r.beams, before)
        n_checked = 0
        for e in range(200):
            off = ref_offsets(cfg, world.pos[e], world.geometry.beam_world_angle(world.beams[e]))
            ok = np.abs(np.abs(off) - hw) > 1e-9
            np.testing.assert_array_equal(r.jammed[e][ok], (np.abs(off) <= hw)[ok])
            np.testing.assert_array_equal(r.jammed_any[e], r.jammed[e].any(axis=0))
            k = r.jammed[e].sum(axis=1)
            np.testing.assert_array_equal(r.rewards[e], np.where(k >= 1, k, -4).astype(float))
            n_checked += ok.sum()
        assert n_checked > 2000
        assert 0.05 < r.jammed.mean() < 0.5  # the sample contains both outcomes in fair numbers


# --------------------------------------------------------------------------------------------
# beam actions
# --------------------------------------------------------------------------------------------
def test_beam_action_adds_clips_and_nan_holds():
    cfg = scenario()
    world = BatchedWorld(cfg, 2)
    world.reset([0, 1])
    seq = [
        ([0.3, -0.2], [[0.3, -0.2], [0.3, -0.2]]),
        ([0.3, -0.2], [[0.6, -0.4], [0.6, -0.4]]),
        ([5.0, -10.0], [[HALF_PI, -HALF_PI]] * 2),
        ([0.1, -0.1], [[HALF_PI, -HALF_PI]] * 2),  # stays at the limit
        ([math.nan, -0.5], [[HALF_PI, -HALF_PI]] * 2),
        ([-0.5, math.nan], [[HALF_PI - 0.5, -HALF_PI]] * 2),
        ([math.inf, -math.inf], [[HALF_PI, -HALF_PI]] * 2),
        ([math.nan, math.nan], [[HALF_PI, -HALF_PI]] * 2),
    ]
    for deltas, expect in seq:
        r = world.step(np.array([deltas, deltas]))
        np.testing.assert_allclose(r.beams, expect, atol=1e-15)
        np.testing.assert_array_equal(world.beams, r.beams)
        assert np.all(np.abs(r.beams) <= BEAM_LIMIT)
    # result beams are a copy: the next step does not change an old result
    old = r.beams.copy()
    world.step(np.array([[-1.0, 1.0], [-1.0, 1.0]]))
    np.testing.assert_array_equal(r.beams, old)


def test_nan_action_holds_beam_per_env():
    cfg = scenario()
    world = BatchedWorld(cfg, 2)
    world.reset([0, 1])
    world.step(np.array([[0.2, 0.1], [-0.2, -0.1]]))
    r = world.step(np.array([[math.nan, 0.1], [0.1, math.nan]]))
    np.testing.assert_allclose(r.beams, [[0.2, 0.2], [-0.1, -0.1]], atol=1e-15)


def test_max_slew_limits_change():
    cfg = scenario(beam__max_slew_deg=5.0)
    s = math.radians(5.0)
    world = BatchedWorld(cfg, 1)
    world.reset(0)
    steps = [
        ([1.0, -1.0], [s, -s]),
        ([0.01, -0.01], [s + 0.01, -s - 0.01]),
        ([-1.0, 1.0], [0.01, -0.01]),
        ([math.nan, s], [0.01, -0.01 + s]),
        ([1.5 * s, -1.5 * s], [0.01 + s, -0.01]),
    ]
    for deltas, expect in steps:
        before = world.beams.copy()
        r = world.step(np.array([deltas]))
        np.testing.assert_allclose(r.beams[0], expect, atol=1e-15)
        assert np.all(np.abs(r.beams - before) <= s + 1e-15)
    for _ in range(40):  # slew-limited steps still end at the clip limit
        r = world.step(np.array([[10.0, -10.0]]))
    np.testing.assert_array_equal(r.beams[0], [HALF_PI, -HALF_PI])


# --------------------------------------------------------------------------------------------
# frame conventions
# --------------------------------------------------------------------------------------------
def test_mirror_frame_flips_jammer_1_bearing_sign():
    body, mirror = scenario(), scenario(sensing__frame="mirror")
    assert list(Geometry.from_config(body).signs) == [1.0, 1.0]
    assert list(Geometry.from_config(mirror).signs) == [1.0, -1.0]
    landing = [[50.0, 60.0], [70.0, 35.0]]
    wb, wm = placed(body, landing), placed(mirror, landing)
    rb, rm = wb.step(np.zeros((1, 2))), wm.step(np.zeros((1, 2)))
    tb, tm = wb.true_bearings()[0], wm.true_bearings()[0]
    # jammer_0 (faces +x) is the same in both conventions
    np.testing.assert_array_equal(tb[0], tm[0])
    assert tb[0, 0] == pytest.approx(math.atan2(10, 50), abs=1e-12)
    # jammer_1: rotation by pi gives the leader (north-west of it) on its right (negative) ...
    assert tb[1, 0] == pytest.approx(-math.atan2(10, 50), abs=1e-12)
    assert tb[1, 1] == pytest.approx(math.atan2(15, 30), abs=1e-12)
    # ... the mirror puts it on the left: the same sign as jammer_0 sees it
    np.testing.assert_allclose(tm[1], -tb[1], atol=1e-12)
    assert np.sign(tm[1, 0]) == np.sign(tm[0, 0]) == 1.0
    np.testing.assert_array_equal(rb.bearings, tb[None])
    np.testing.assert_array_equal(rm.bearings, tm[None])


def test_mirror_and_body_agree_for_the_same_world_beam():
    body, mirror = scenario(world__repeat_prob=0.5), scenario(world__repeat_prob=0.5, sensing__frame="mirror")
    E, T = 8, 150
    wb, wm = BatchedWorld(body, E), BatchedWorld(mirror, E)
    wb.reset(np.arange(E)), wm.reset(np.arange(E))
    rng = np.random.default_rng(3)
    n_jammed = 0
    for _ in range(T):
        d = rng.normal(0.0, 0.3, size=(E, 2))
        dm = d * np.array([1.0, -1.0])  # the same world-frame beam motion for jammer_1
        rb, rm = wb.step(d), wm.step(dm)
        np.testing.assert_array_equal(rm.beams, rb.beams * np.array([1.0, -1.0]))
        np.testing.assert_allclose(
            wb.geometry.beam_world_angle(rb.beams), wm.geometry.beam_world_angle(rm.beams), atol=1e-12
        )
        np.testing.assert_array_equal(wb.pos, wm.pos)
        np.testing.assert_array_equal(rb.jammed, rm.jammed)
        np.testing.assert_array_equal(rb.rewards, rm.rewards)
        np.testing.assert_allclose(wrap(rm.bearings[:, 1] + rb.bearings[:, 1]), 0.0, atol=1e-12)
        np.testing.assert_array_equal(rm.bearings[:, 0], rb.bearings[:, 0])
        n_jammed += rb.jammed.sum()
    assert n_jammed > 50  # the comparison covered jammed cases too
