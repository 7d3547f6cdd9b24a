"""Tests of the batched jamming world (jam_sim.world; SPEC.md sections 1-3) and JamMetrics.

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
from jam_sim.metrics import JamMetrics
from jam_sim.world import (
    ACTION_LEFT,
    ACTION_RIGHT,
    ACTION_STRAIGHT,
    BEAM_LIMIT,
    KIND_AIM,
    KIND_RANDOM,
    KIND_REPEAT,
    BatchedWorld,
    Geometry,
    _aim_action,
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


def test_followers_start_clipped_to_region():
    cfg = load_scenario("paper_2v4", overrides={"world.follower_start": [50.0, 15.0]})
    world = BatchedWorld(cfg, 1)
    world.reset(0)
    np.testing.assert_array_equal(world.pos[0], [[50, 60], [50, 15], [50, 5], [50, 0]])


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
