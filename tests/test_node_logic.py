"""The nodes' logic without processes: the simulator's lockstep / realtime command rules and the
agent's bounded statistics (the nodes only translate messages into these calls)."""
import math

import numpy as np

from jam_agent.agent_core import LATENCY_WINDOW, AgentCore
from jam_contract.records import BeamCommand
from jam_sim.simulation import SETTLE_MAX_EXTRA_S, SETTLE_S, SimulatorCore, settled


RUN = 0x2A  # the run id the cores below are given


def _cmd(episode, step, delta=0.1, run_id=RUN):
    return BeamCommand(episode, step, 0, delta, 0.0, run_id)


def test_lockstep_step_completes_with_the_last_command_and_counts_a_missing_one_at_timeout(cfg):
    core = SimulatorCore(cfg, seed=0, dt_ns=100_000_000, run_id=RUN)
    core.start_episode(0)
    core.begin_step(0)
    assert core.offer_command(0, _cmd(0, 0, 0.2), "lockstep") and not core.step_complete()
    assert core.offer_command(1, _cmd(0, 0, -0.1), "lockstep") and core.step_complete()
    assert core.take_deltas("lockstep").tolist() == [0.2, -0.1] and core.missed.tolist() == [0, 0]
    core.begin_step(1)
    core.offer_command(0, _cmd(0, 1), "lockstep")
    assert not core.step_complete()
    assert core.take_deltas("lockstep").tolist() == [0.1, 0.0]  # the timeout: jammer 1 holds its beam
    assert core.missed.tolist() == [0, 1]


def test_stale_commands_are_refused_and_a_non_finite_delta_holds_the_beam_at_once(cfg):
    core = SimulatorCore(cfg, seed=0, dt_ns=1, run_id=RUN)
    core.start_episode(3)
    core.begin_step(5)
    assert not core.offer_command(0, _cmd(2, 5), "lockstep")  # an older episode
    assert not core.offer_command(0, _cmd(3, 4), "lockstep")  # a step already taken
    assert core.offer_command(0, _cmd(3, 5, math.nan), "lockstep")
    assert core.offer_command(1, _cmd(3, 5, 0.3), "lockstep") and core.step_complete()
    assert core.take_deltas("lockstep").tolist() == [0.0, 0.3]
    assert core.rejected == {"stale": 2, "non-finite delta": 1} and core.missed.tolist() == [0, 0]


def test_a_command_of_another_run_is_refused_and_every_run_gets_its_own_random_id(cfg):
    core = SimulatorCore(cfg, seed=0, dt_ns=1, run_id=RUN)
    core.start_episode(0)
    core.begin_step(0)
    assert not core.offer_command(0, _cmd(0, 0, run_id=RUN + 1), "lockstep")  # same episode and step
    assert core.rejected == {"another run": 1} and not core.commands[0]
    ids = {SimulatorCore(cfg, seed=0, dt_ns=1).run_id for _ in range(20)}  # the same seed: other runs
    assert len(ids) == 20 and all(0 < i < 2**63 for i in ids)


def test_realtime_applies_the_newest_command_and_drops_older_ones(cfg):
    core = SimulatorCore(cfg, seed=0, dt_ns=1, run_id=RUN)
    core.start_episode(0)
    core.begin_step(4)
    for step, delta in ((2, 0.1), (3, 0.2), (4, 0.3)):
        core.offer_command(0, _cmd(0, step, delta), "realtime")
    assert core.take_deltas("realtime").tolist() == [0.3, 0.0] and core.missed.tolist() == [0, 1]
    assert core.commands[0] == {}  # nothing old is left to apply later


def test_a_new_episode_forgets_the_commands_of_the_last(cfg):
    core = SimulatorCore(cfg, seed=0, dt_ns=1, run_id=RUN)
    core.start_episode(0)
    core.begin_step(0)
    core.offer_command(0, _cmd(0, 7), "lockstep")
    core.start_episode(1)
    assert all(c == {} for c in core.commands)


def test_agent_latency_statistics_stay_bounded(cfg):
    core = AgentCore(cfg, 0, 0)
    for i in range(LATENCY_WINDOW + 500):
        core.latencies_ns.append(i)
    stats = core.stats()["latency_ms"]
    assert len(core.latencies_ns) == LATENCY_WINDOW and stats["n"] == LATENCY_WINDOW
    assert np.isclose(stats["max"], (LATENCY_WINDOW + 499) / 1e6)  # the newest decisions are kept


def test_agent_counts_bearings_that_state_another_noise_than_its_own(cfg):
    from jam_contract.records import Observation

    core = AgentCore(cfg, 0, 0)
    p_m = cfg.sensing.bearing_noise_std
    core.decide(Observation(0, 0, 0, 0.0, np.array([0.1, -0.2]), p_m))
    core.decide(Observation(0, 1, 0, 0.0, np.array([0.1, -0.2]), p_m * 2))
    assert core.counters["noise_std_mismatch"] == 1 and core.counters["decisions"] == 2


def test_agent_starts_afresh_for_a_new_run_and_bounds_episodes_within_one(cfg):
    """A restarted simulator (a new run id) numbers its episodes from 0 again: the agent follows it,
    where the old rule (never go back an episode) would drop every Bearings as stale. Within a run,
    going back or jumping far ahead is still refused."""
    from jam_agent.agent_core import MAX_EPISODE_ADVANCE
    from jam_contract.records import Observation

    def obs(run, episode, step):
        return Observation(episode, step, 0, 0.0, np.array([0.1, -0.2]), cfg.sensing.bearing_noise_std, run)

    core = AgentCore(cfg, 0, 0)
    assert core.decide(obs(7, 5, 0)) and core.decide(obs(7, 5, 1))
    assert core.decide(obs(7, 4, 0)) is None  # stale within run 7
    assert core.decide(obs(7, 5 + MAX_EPISODE_ADVANCE + 1, 0)) is None
    assert core.decide(obs(9, 0, 0)) is not None  # run 9 starts at episode 0
    assert (core.run_id, core.episode, core.last_step) == (9, 0, 0)
    assert core.counters["runs"] == 2 and core.counters["decisions"] == 3
    assert core.rejected == {"stale episode": 1, "episode out of range": 1}


def test_a_second_run_while_one_is_under_way_is_refused_and_followed_once_the_first_is_silent(cfg):
    """Two simulators on one domain (the second missed the first in discovery): the agent keeps
    answering the run under way and refuses the other's Bearings, counted, instead of switching
    runs at every message; a run that has gone silent (a simulator restarted) is replaced at once.
    In-process (no arrival time) every new run is followed, as before."""
    from jam_agent.agent_core import RUN_SILENCE_S
    from jam_contract.records import Observation

    def obs(run, step, bearings=(0.1, -0.2)):
        return Observation(0, step, 0, 0.0, np.array(bearings), cfg.sensing.bearing_noise_std, run)

    core = AgentCore(cfg, 0, 0)
    now = 100.0
    for step in range(5):  # run 7 at 100 steps/s
        assert core.decide(obs(7, step), now_s=now) is not None
        now += 0.01
    assert core.decide(obs(9, 0), now_s=now) is None and core.last_rejection == "another run while one is under way"
    assert core.decide(obs(7, 5), now_s=now) is not None  # run 7 goes on undisturbed
    assert core.decide(obs(9, 1), now_s=now + RUN_SILENCE_S + 0.01) is not None  # run 7 has stopped sending
    assert core.run_id == 9 and core.counters["runs"] == 2
    assert core.rejected == {"another run while one is under way": 1, "episode joined mid-way": 1}
    slow = AgentCore(cfg, 0, 0)  # a run at 0.5 steps/s: its own gaps are no silence
    for step in range(3):
        assert slow.decide(obs(7, step), now_s=2.0 * step) is not None
    assert slow.decide(obs(9, 0), now_s=4.0 + 1.5) is None
    free = AgentCore(cfg, 0, 0)  # in-process: no arrival times
    assert free.decide(obs(7, 0)) is not None and free.decide(obs(9, 0)) is not None
    # a bearing that is no wrapped angle is refused before anything changes (the run, the step)
    assert core.decide(obs(9, 2, (1e300, 0.0)), now_s=now + 2) is None and core.last_rejection == "malformed bearings"
    assert (core.run_id, core.last_step) == (9, 1)


def test_a_staged_policy_takes_over_at_the_committed_step_or_at_a_new_run(cfg, tmp_path):
    """jam swap's two phases in the agent: a held policy waits; committed at (run, episode, step) it
    takes over at the first step at or after it (or at the first step of another run); a commit for
    a step already passed, or with nothing staged, is refused; cancel drops it."""
    from jam_agent.checkpoint import save_policy
    from jam_agent.team import make_actor
    from jam_contract.records import Observation

    other = tmp_path / "other.safetensors"
    save_policy(other, make_actor(cfg, 7), cfg)

    def obs(run, episode, step):
        return Observation(episode, step, 0, 0.0, np.array([0.1, -0.2]), cfg.sensing.bearing_noise_std, run)

    core = AgentCore(cfg, 0, 0)
    first = core.version
    assert core.commit(RUN, 0, 5) == "no policy staged"
    for t in range(3):
        core.decide(obs(RUN, 0, t))
    new = core.load(str(other), hold=True)
    assert core.position() == (RUN, 0, 2)
    core.decide(obs(RUN, 0, 3))
    assert core.version == first  # held: no commit yet
    assert "already passed" in core.commit(RUN, 0, 3)
    assert core.commit(RUN, 0, 6) is None
    for t in (4, 5):
        core.decide(obs(RUN, 0, t))
        assert core.version == first
    core.decide(obs(RUN, 0, 6))
    assert core.version == new and core.counters["swaps"] == 1
    core.load(str(other), hold=True)  # staged again, then cancelled: nothing changes
    core.cancel()
    assert core.pending is None and core.commit(RUN, 0, 9) == "no policy staged"
    again = AgentCore(cfg, 0, 0)
    again.decide(obs(RUN, 0, 0))
    again.load(str(other), hold=True)
    assert again.commit(RUN, 0, 300) is None
    again.decide(obs(RUN + 1, 0, 0))  # the run ended before that step: the next run's first step
    assert again.version == new


def test_a_commit_past_the_episode_end_counts_on_and_a_late_cancel_says_so(cfg, tmp_path):
    """jam swap adds its margin to the furthest agent's step without knowing the episode length: a
    step past the end counts on into the next episode (read as "the next episode's first step", it
    came at once for an agent at the end of the episode while the other, already past, refused). A
    cancel after the committed policy took over reports failure, so jam swap can say the agents split."""
    from jam_agent.checkpoint import save_policy
    from jam_agent.team import make_actor
    from jam_contract.records import Observation

    other = tmp_path / "other.safetensors"
    save_policy(other, make_actor(cfg, 7), cfg)
    steps = cfg.world.episode_steps

    def obs(episode, step):
        return Observation(episode, step, 0, 0.0, np.array([0.1, -0.2]), cfg.sensing.bearing_noise_std, RUN)

    ahead, behind = AgentCore(cfg, 0, 0), AgentCore(cfg, 1, 0)
    for core in (ahead, behind):
        core.decide(obs(4, steps - 1))
        core.load(str(other), hold=True)
    ahead.decide(obs(5, 0))
    ahead.decide(obs(5, 1))
    assert ahead.commit(RUN, 4, steps + 10) is None and behind.commit(RUN, 4, steps + 10) is None
    assert ahead.pending_at == (RUN, 5, 10)
    first = behind.version
    for t in range(0, 10):
        behind.decide(obs(5, t))
        assert behind.version == first  # not at the next episode's first step
    behind.decide(obs(5, 10))
    assert behind.version != first and not behind.cancel()  # too late: it acts already
    late = AgentCore(cfg, 0, 0)
    late.decide(obs(5, 3))
    late.load(str(other), hold=True)
    assert "already passed" in late.commit(RUN, 4, steps + 2)
    assert late.cancel() and late.pending is None  # staged, not yet acting: cancelled


def test_a_resent_commit_is_accepted_again_pending_or_taken_over_but_not_after_a_cancel(cfg, tmp_path):
    """jam swap resends a request it had no answer to (the answer can be lost while discovery is
    under way): the same commit again must not turn a swap that happened into a reported failure."""
    from jam_agent.checkpoint import save_policy
    from jam_agent.team import make_actor
    from jam_contract.records import Observation

    other = tmp_path / "other.safetensors"
    save_policy(other, make_actor(cfg, 7), cfg)

    def obs(step):
        return Observation(0, step, 0, 0.0, np.array([0.1, -0.2]), cfg.sensing.bearing_noise_std, RUN)

    core = AgentCore(cfg, 0, 0)
    core.decide(obs(0))
    new = core.load(str(other), hold=True)
    assert core.commit(RUN, 0, 3) is None and core.commit(RUN, 0, 3) is None  # pending: the same again
    assert core.commit(RUN, 0, 4) == "no policy staged"  # another step is not a resend
    for t in (1, 2, 3):
        core.decide(obs(t))
    assert core.version == new and core.counters["swaps"] == 1
    assert core.commit(RUN, 0, 3) is None  # taken over already: the resend still succeeds
    core.load(str(other), hold=True)
    assert "already passed" in core.commit(RUN, 0, 3)  # staged anew: a new swap, not a resend
    assert core.commit(RUN, 0, 8) is None and core.cancel()
    assert core.commit(RUN, 0, 8) == "no policy staged"  # cancelled: a late copy does not revive it


def test_a_summary_with_no_step_is_strict_json(cfg):
    """A simulator stopped before its first step: its summary's means are NaN, which json.dumps writes
    as NaN (no JSON reader but Python's takes it); json_safe writes null."""
    import json

    from jam_contract.records import json_safe

    summary = SimulatorCore(cfg, 0, 100_000_000, RUN).summary()
    assert any(isinstance(v, float) and v != v for v in summary.values())  # NaN before the fix
    text = json.dumps(json_safe(summary), default=float, allow_nan=False)  # raises on NaN
    assert json.loads(text)["mean_episode_reward"] is None


def test_the_simulator_settles_longer_while_nodes_still_appear_but_not_for_ever():
    """After matching its agents it waits SETTLE_S; while the graph still shows new nodes (another
    system being discovered, whose simulator it must see before sending a step) it waits on, at most
    SETTLE_MAX_EXTRA_S more."""
    assert not settled(SETTLE_S - 0.1, False)
    assert settled(SETTLE_S, False)
    assert not settled(SETTLE_S + 1.0, True)
    assert settled(SETTLE_S + SETTLE_MAX_EXTRA_S, True)
