"""Rollout datasets read from recorded bags.

Joins every jammer's decision records (/jammer_<w>/decision) with the jam status (rewards, jam
flags: /world/jam_status) and the episode events (/world/episode) by episode and step. An episode
is used only when it is complete: START and END events, and for every step one jam status and one
decision per jammer. Anything else is left out and counted, never silently used. An episode recorded
with another configuration than the trainer's (another scenario, jammer or adversary count, number
of steps per episode, or actor input size) is left out for that, the cause, rather than for what it
makes look missing or malformed.
"""
from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Optional

import numpy as np

from jam_agent.acting import apply_action
from jam_contract import records as rec
from jam_contract import topics
from jam_sim.config import ScenarioConfig
from jam_sim.world import BatchedWorld, global_state, global_state_dim

from jam_bag import GAP_TOPIC, iter_messages

from ..learning.rollouts import RolloutBatch


@dataclass
class DatasetReport:
    bags: list = field(default_factory=list)
    episodes_seen: int = 0
    episodes_used: int = 0
    runs: int = 0  # simulator runs (run ids) the episodes came from
    left_out: dict = field(default_factory=dict)  # reason -> count
    left_out_episodes: dict = field(default_factory=dict)  # reason -> [episode names], in the order read
    malformed_messages: int = 0
    truncated_bags: int = 0

    def leave_out(self, reason: str, episode: Optional[str] = None) -> None:
        self.left_out[reason] = self.left_out.get(reason, 0) + 1
        if episode is not None:
            self.left_out_episodes.setdefault(reason, []).append(episode)

    def _which(self, reason: str, shown: int = 3) -> str:
        names = self.left_out_episodes.get(reason, [])
        if not names:
            return ""
        more = f" and {len(names) - shown} more" if len(names) > shown else ""
        return f" [episode{'s' if len(names) > 1 else ''} {', '.join(names[:shown])}{more}]"

    def line(self) -> str:
        out = f"{self.episodes_used} of {self.episodes_seen} episodes complete and used"
        if self.runs > 1:
            out += f" (from {self.runs} runs)"
        if self.left_out:
            # "; " between reasons: a reason may hold a comma
            out += "; left out: " + "; ".join(f"{n} {r}{self._which(r)}" for r, n in sorted(self.left_out.items()))
        if self.malformed_messages:
            out += f"; {self.malformed_messages} malformed messages skipped"
        if self.truncated_bags:
            out += f"; {self.truncated_bags} bag(s) truncated (read up to the last complete chunk)"
        return out


def _commands_applied(status: dict, decisions: dict, cfg: ScenarioConfig, T: int, W: int) -> bool:
    """Did every beam move as its decision said? A command that timed out (the beam held) leaves a
    decision record whose action was never taken: training on it would credit the wrong action."""
    beam = np.zeros(W)  # every episode starts with the beams straight ahead
    for t in range(T):
        action = np.array([decisions[(t, w)].action for w in range(W)])
        expected = apply_action(beam, action, cfg.beam.max_slew)
        beam = np.asarray(status[t].beam_angles, dtype=np.float64)
        if not np.allclose(beam, expected, rtol=0.0, atol=1e-9):
            return False
    return True


def _states(cfg: ScenarioConfig, status: dict, truth: dict, T: int) -> np.ndarray:
    """(T, S) global state at each decision: positions after the previous step (the configured starts
    at step 0) and the beams after the previous step (straight ahead at step 0)."""
    pos = BatchedWorld(cfg, 1).initial_positions()
    beams = np.zeros(cfg.num_jammers)
    out = []
    for t in range(T):
        out.append(global_state(cfg, pos, beams, t))
        pos = np.asarray(truth[t].positions, dtype=np.float64)
        beams = np.asarray(status[t].beam_angles, dtype=np.float64)
    return np.stack(out)


@dataclass
class _Records:
    """What the bags hold, keyed by (run, episode): a restarted simulator numbers its episodes again
    (another run id), and one run may span bags (a restarted recorder). Runs are numbered in the order
    the bags show them; messages without a run id (0) count as one run per bag."""

    runs: dict = field(default_factory=dict)  # run id (or ("bag", index) for id 0) -> run number
    decisions: dict = field(default_factory=lambda: defaultdict(dict))  # key -> {(step, jammer): DecisionRecord}
    status: dict = field(default_factory=lambda: defaultdict(dict))  # key -> {step: JamStatus}
    events: dict = field(default_factory=lambda: defaultdict(dict))  # key -> {event: EpisodeEvent}
    truth: dict = field(default_factory=lambda: defaultdict(dict))  # key -> {step: GroundTruth}
    spans: dict = field(default_factory=dict)  # key -> [log time of START, of END] (the recorder's clock)
    gaps: list = field(default_factory=list)  # [(from_ns, to_ns)]: the recorder lost a publisher meanwhile

    def key(self, bag: int, run_id: int, episode: int) -> tuple:
        run = self.runs.setdefault(run_id or ("bag", bag), len(self.runs))
        return run, episode

    def episodes(self) -> list:
        return sorted(set(self.decisions) | set(self.status) | set(self.events))


def _message_readers(cfg: ScenarioConfig, states: bool) -> dict:
    """topic -> (add(records, bag index, raw message)): decode one message and file it. The sizes that
    depend on the configuration (actor input, jammer and adversary counts) are checked per episode
    (_misfit): a message of another configuration is filed, and its episode left out for that; a
    message inconsistent in itself is malformed."""
    from rclpy.serialization import deserialize_message

    from jam_contract import codecs
    from jam_interfaces.msg import DecisionRecord, EpisodeEvent, GroundTruth, JamStatus
    from std_msgs.msg import String

    W = cfg.num_jammers

    def decision(w: int):
        def add(r: _Records, b: int, data: bytes, t: int) -> None:
            d = codecs.msg_to_decision(deserialize_message(data, DecisionRecord))
            r.decisions[r.key(b, d.run_id, d.episode)][(d.step, w)] = d
        return add

    def jam_status(r: _Records, b: int, data: bytes, t: int) -> None:
        m = deserialize_message(data, JamStatus)
        s = codecs.msg_to_jam_status(m, len(m.rewards), len(m.jammed))  # beams must match rewards, counts flags
        r.status[r.key(b, s.run_id, s.episode)][s.step] = s

    def ground_truth(r: _Records, b: int, data: bytes, t: int) -> None:
        g = codecs.msg_to_ground_truth(deserialize_message(data, GroundTruth))  # headings as positions
        r.truth[r.key(b, g.run_id, g.episode)][g.step] = g

    def episode_event(r: _Records, b: int, data: bytes, t: int) -> None:
        e = codecs.msg_to_episode_event(deserialize_message(data, EpisodeEvent))
        key = r.key(b, e.run_id, e.episode)
        r.events[key][e.event] = e
        r.spans.setdefault(key, [t, t])[1 if e.event != rec.EPISODE_START else 0] = t

    def gap(r: _Records, b: int, data: bytes, t: int) -> None:
        g = json.loads(deserialize_message(data, String).data)
        r.gaps.append((int(g["from_ns"]), int(g["to_ns"])))

    readers = {topics.jammer_topic(w, topics.DECISION): decision(w) for w in range(W)}
    readers[topics.JAM_STATUS] = jam_status
    readers[topics.EPISODE] = episode_event
    readers[GAP_TOPIC] = gap
    if states:
        readers[topics.GROUND_TRUTH] = ground_truth
    return readers


def _read_bags(bags: Iterable, readers: dict, report: DatasetReport) -> _Records:
    """Every message of the wanted topics in ``bags``; malformed ones and truncated bags are counted."""
    from jam_contract import codecs

    records = _Records()
    for b, bag in enumerate(bags):
        report.bags.append(str(bag))
        it = iter_messages(Path(bag), list(readers))
        for topic, _type, t, data in it:
            try:
                readers[topic](records, b, data, t)
            except (codecs.CodecError, ValueError, TypeError, KeyError):
                report.malformed_messages += 1
        if getattr(it, "truncated", False):
            report.truncated_bags += 1
    return records


def _misfit(key, records: _Records, cfg: ScenarioConfig, input_dim: int) -> Optional[str]:
    """How the episode ``key`` was recorded with another configuration than ``cfg`` and an actor input
    of ``input_dim`` (the report's reason), or None. Its events name the scenario (END: the number of
    steps), its jam status and ground truth the jammer and adversary counts, its decision records the
    actor input size."""
    W, M, T = cfg.num_jammers, cfg.num_adversaries, cfg.world.episode_steps
    ev, st, de = records.events.get(key, {}), records.status.get(key, {}), records.decisions.get(key, {})
    names = sorted({e.scenario for e in ev.values()} - {cfg.name, ""})
    if names:
        return f"recorded in scenario '{names[0]}', this configuration is '{cfg.name}' (--scenario)"
    shapes = {(s.rewards.size, s.jammed.size) for s in st.values()}
    shapes |= {(W, g.positions.shape[0]) for g in records.truth.get(key, {}).values()}
    if shapes - {(W, M)}:
        w, m = min(shapes - {(W, M)})
        return (f"recorded with {w} jammers and {m} adversaries, this configuration has {W} and {M} "
                "(world.num_jammers, world.num_adversaries)")
    end = ev.get(rec.EPISODE_END)
    if end is not None:
        if end.steps != T:
            return f"recorded with {end.steps} steps per episode, this configuration has {T} (world.episode_steps)"
    elif max([s + 1 for s in st] + [t + 1 for t, _ in de] + [e.steps for e in ev.values()], default=0) > T:
        # cut before its END (or aborted) past this configuration's last step
        return f"recorded with more than {T} steps per episode, this configuration has {T} (world.episode_steps)"
    sizes = sorted({d.belief_input.size for d in de.values()} - {input_dim})
    if sizes:
        return (f"decision records hold {' or '.join(map(str, sizes))} actor inputs, this recipe's actor takes "
                f"{input_dim} (a policy trained with another recipe or encoding?)")
    return None


def _incomplete(key, records: _Records, cfg: ScenarioConfig, input_dim: int, states: bool) -> Optional[str]:
    """Why the episode ``key`` cannot be used (the report's reason), or None when it is complete. One
    recorded with another configuration is counted under that (_misfit): it is why, whatever else it
    lacks. An incomplete episode that a recording gap overlaps is counted under the gap: it is why. (A
    complete one is used: a gap can also be a node that ended and a new one of the same name, e.g. the
    next simulator run.)"""
    reason = _misfit(key, records, cfg, input_dim)
    if reason is not None:
        return reason
    reason = _missing(key, records, cfg, states)
    if reason is not None and key in records.spans:
        start, end = records.spans[key]
        if any(g_from <= end and g_to >= start for g_from, g_to in records.gaps):
            return "with a recording gap (a publisher lost and found again)"
    return reason


def _missing(key, records: _Records, cfg: ScenarioConfig, states: bool) -> Optional[str]:
    W, T = cfg.num_jammers, cfg.world.episode_steps
    ev, st, de = records.events.get(key, {}), records.status.get(key, {}), records.decisions.get(key, {})
    if rec.EPISODE_START not in ev:
        return "without a START event"
    if rec.EPISODE_END not in ev:
        return "aborted" if rec.EPISODE_ABORT in ev else "without an END event"
    if len(st) != T or set(st) != set(range(T)):
        return "missing jam status"
    if set(de) != {(t, w) for t in range(T) for w in range(W)}:
        return "missing decision records"
    if not _commands_applied(st, de, cfg, T, W):
        return "with commands not applied (timeouts)"
    if states and set(records.truth.get(key, {})) != set(range(T)):
        return "missing ground truth"
    return None


def _batch(rows: list, records: _Records, cfg: ScenarioConfig, input_dim: int, states: bool) -> RolloutBatch:
    """The complete episodes ``rows`` [(key, jam status, decisions)] as one RolloutBatch."""
    W, M, T = cfg.num_jammers, cfg.num_adversaries, cfg.world.episode_steps
    N, D = len(rows), input_dim
    batch = RolloutBatch(
        inputs=np.zeros((N, T, W, D), np.float32), actions=np.zeros((N, T, W)), log_probs=np.zeros((N, T, W)),
        rewards=np.zeros((N, T, W)), jammed=np.zeros((N, T, M), bool), episodes=np.zeros(N, np.int64), versions=[])
    if states:
        batch.states = np.stack([_states(cfg, st, records.truth[key], T) for key, st, _ in rows]) if rows else \
            np.zeros((0, T, global_state_dim(cfg)), np.float32)
    for n, ((_, ep), st, de) in enumerate(rows):
        batch.episodes[n] = ep
        for t in range(T):
            batch.rewards[n, t] = st[t].rewards
            batch.jammed[n, t] = st[t].jammed
            for w in range(W):
                d = de[(t, w)]
                batch.inputs[n, t, w] = d.belief_input
                batch.actions[n, t, w] = d.action
                batch.log_probs[n, t, w] = d.log_prob
        # the versions that acted, in the order they took over ("a+b": a swap within the episode)
        batch.versions.append("+".join(dict.fromkeys(de[k].policy_version for k in sorted(de))))
    return batch


def read_rollouts(bags: Iterable, cfg: ScenarioConfig, input_dim: int,
                  states: bool = False) -> tuple[RolloutBatch, DatasetReport]:
    """Every complete episode in ``bags`` (directories), as one RolloutBatch, and the report.

    With ``states``, the batch also holds the global state (from /world/ground_truth) for a
    centralized critic on the true state; an episode without every ground-truth step is left out.
    """
    report = DatasetReport()
    records = _read_bags(bags, _message_readers(cfg, states), report)
    keys = records.episodes()
    report.episodes_seen, report.runs = len(keys), len(records.runs)
    rows = []
    for key in keys:
        reason = _incomplete(key, records, cfg, input_dim, states)
        if reason is not None:
            run, episode = key
            report.leave_out(reason, str(episode) if report.runs == 1 else f"{episode} (run {run + 1})")
            continue
        rows.append((key, records.status[key], records.decisions[key]))
    report.episodes_used = len(rows)
    return _batch(rows, records, cfg, input_dim, states), report
