"""`jam report reliability`: every fault of the reliability issue and every kind of bad input, run for
real against the live system and the libraries, as one table (docs/reliability.md).

Each check returns a Row: what was done, what is expected, what was observed, the messages lost in
completed episodes (from the bags: in every episode with START and END, each simulator topic must
have a message per step and per jammer, and each agent's decisions and commands must pair up), and
the time to recover where a fault has one. --quick runs the checks that take seconds (the suite runs
it); the full run takes a few minutes.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

SCENARIO = "paper_2v2"


@dataclass
class Row:
    check: str
    expected: str
    observed: str
    ok: bool
    lost: Optional[int] = None  # messages lost in completed episodes
    recover_s: Optional[float] = None

    def as_json(self) -> dict:
        return dict(self.__dict__)


@dataclass
class Check:
    number: str  # the fault number, or "input"
    name: str
    run: Callable[[Path], Row]
    quick: bool


# -- helpers ---------------------------------------------------------------------------------------
def fresh_domain() -> str:
    """A ROS domain for one check's system (the suite's test of this page hands out its own)."""
    return str(random.SystemRandom().randint(1, 100))


def _env() -> dict:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=fresh_domain(), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    return env


def _jam(args: list[str], env: dict) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "jam_training.cli", *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _finish(p: subprocess.Popen, timeout: float = 240.0) -> tuple[int, str, str]:
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, err = p.communicate()
    return p.returncode, out, err


def _pids(*needles: str) -> list[int]:
    """Processes whose command line holds every needle (the nodes of one run: its params file)."""
    found = []
    for d in Path("/proc").iterdir():
        with contextlib.suppress(OSError):
            if d.name.isdigit():
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                if all(n in cmd for n in needles) and "ip netns" not in cmd:
                    found.append(int(d.name))
    return found


def _wait(predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.1)
    return False


def bag_loss(bags: list[Path], num_jammers: int, steps: int) -> tuple[int, int]:
    """Messages missing from the episodes the bags hold with START and END (see the module doc), and
    from those split across two bags by a recorder restart (the one under way when it died: up to
    one flush interval may be lost there, by design)."""
    from rclpy.serialization import deserialize_message

    from jam_bag import iter_messages
    from jam_bag.recorder import message_class
    from jam_contract import topics

    per_step = {topics.JAM_STATUS: 1, topics.GROUND_TRUTH: 1}
    per_jammer = [topics.BEARINGS, topics.BEAM_STATE]
    types = topics.system_topic_types(num_jammers)
    counts: dict = {}
    ends: dict = {}
    checked = {topics.EPISODE, *per_step} | {topics.jammer_topic(w, t) for w in range(num_jammers)
                                             for t in per_jammer + [topics.DECISION, topics.BEAM_COMMAND]}
    for b, bag in enumerate(bags):
        for topic, _, _, data in iter_messages(bag, sorted(checked)):
            m = deserialize_message(data, message_class(types[topic]))
            key = (m.run_id, m.episode)
            if topic == topics.EPISODE:
                ends.setdefault(key, {})[m.event] = b
            else:
                counts.setdefault(key, {}).setdefault(topic, set()).add(m.step)
    lost, split = 0, 0
    for key, events in ends.items():
        if not {0, 1} <= set(events):  # START and END: a completed episode
            continue
        got = counts.get(key, {})
        wanted = {t: steps for t in per_step} | {topics.jammer_topic(w, t): steps for w in range(num_jammers)
                                                 for t in per_jammer}
        missing = sum(max(0, n - len(got.get(t, ()))) for t, n in wanted.items())
        for w in range(num_jammers):
            decisions = got.get(topics.jammer_topic(w, topics.DECISION), set())
            commands = got.get(topics.jammer_topic(w, topics.BEAM_COMMAND), set())
            either = decisions | commands  # one without the other where the stream went on: a loss
            missing += sum(1 for t in decisions ^ commands if t + 1 in either)  # (else the node died there)
        if events[0] == events[1]:
            lost += missing
        else:
            split += missing
    return lost, split


def _shipped_input_dim(cfg) -> int:
    """The input size of the policy the agents run by default (their decision records carry it)."""
    from jam_agent.checkpoint import load_policy
    from jam_agent.policies import default_policy_path

    return load_policy(str(default_policy_path()), cfg).actor.input_dim


def _whole_episodes(bags: list[Path]) -> int:
    """Episodes with START and END in one bag."""
    from rclpy.serialization import deserialize_message

    from jam_bag import iter_messages
    from jam_contract import topics
    from jam_interfaces.msg import EpisodeEvent

    events = [{(m.run_id, m.episode, m.event) for m in (deserialize_message(d, EpisodeEvent)
               for _, _, _, d in iter_messages(bag, [topics.EPISODE]))} for bag in bags]
    return sum(1 for ev in events for run, episode, kind in ev if kind == 0 and (run, episode, 1) in ev)


def _longest_silence(bags: list[Path], topic: str) -> float:
    from jam_bag import iter_messages

    times = sorted(t for bag in bags for _, _, t, _ in iter_messages(bag, [topic]))
    return float(np.max(np.diff(times)) / 1e9) if len(times) > 1 else 0.0


def _up_with_kill(out: Path, victim: str, episodes: int = 6) -> tuple[int, dict, float, list[Path]]:
    """`jam up --episodes N --record` with one node kill -9'd once recording is under way."""
    from jam_bag import messages_recorded

    env, bag, logs = _env(), out / "bag", out / "run"
    p = _jam(["up", "--episodes", str(episodes), "--record", str(bag), "--log-dir", str(logs), "--json"], env)
    killed_at = math.nan
    if _wait(lambda: messages_recorded(bag) > 3000, 90):
        for pid in _pids(victim, str(logs)):
            os.kill(pid, signal.SIGKILL)
            killed_at = time.monotonic()
    code, stdout, _ = _finish(p)
    result = json.loads(stdout) if stdout.strip().startswith("{") else {}
    return code, result, killed_at, [Path(b) for b in result.get("bags", [])]


# -- the faults of the issue ----------------------------------------------------------------------
def agent_killed(out: Path) -> Row:
    from jam_contract import topics

    code, r, _, bags = _up_with_kill(out, "__ns:=/jammer_0")
    restarts = r.get("restarts", {}).get("jammer_0.agent", 0)
    lost = bag_loss(bags, 2, 400)[0] if bags else None
    silence = _longest_silence(bags, topics.jammer_topic(0, topics.DECISION)) if bags else None
    return Row("kill -9 of jammer_0's agent during `jam up --episodes 6 --record`",
               "restarted; the run goes on (beam held); exit 0 with 6 episodes and the restart in the summary",
               f"exit {code}, {r.get('episodes_completed')} episodes, restarts {r.get('restarts')}, missed "
               f"{r.get('missed_commands')}", code == 0 and r.get("episodes_completed") == 6 and restarts == 1
               and lost == 0, lost, silence)


def recorder_killed(out: Path) -> Row:
    code, r, _, bags = _up_with_kill(out, "lib/jam_bag/recorder")
    lost, split = bag_loss(bags, 2, 400) if bags else (None, None)
    gap = None
    if len(bags) == 2 and all(b.exists() for b in bags):
        from jam_bag import bag_info

        first, second = bag_info(bags[0]), bag_info(bags[1])
        gap = (second["start_ns"] - first["end_ns"]) / 1e9 if first["end_ns"] and second["start_ns"] else None
    whole = _whole_episodes(bags) if bags else 0
    return Row("kill -9 of the recorder during `jam up --episodes 6 --record`",
               "restarted into <bag>.1; the simulator held until it is ready; only the episodes in the last "
               "unflushed second (at most 2 at full speed) lose messages; the others whole, nothing lost",
               f"exit {code}, {r.get('episodes_completed')} episodes, restarts {r.get('restarts')}, bags "
               f"{[b.name for b in bags]}; {whole} episodes whole in the bags, {split} messages missing from the "
               "episode split by the restart", code == 0 and r.get("episodes_completed") == 6 and len(bags) == 2
               and lost == 0 and whole >= 4, lost, gap)


def simulator_fails(out: Path) -> Row:
    t0 = time.monotonic()
    # positive, so past jam up's own check, but below the simulator's range (1e-6)
    code, _, err = _finish(_jam(["up", "--episodes", "2", "--rate", "1e-7", "--log-dir", str(out)], _env()), 120)
    said = next((line for line in err.splitlines() if "rate" in line), "")
    why = said or next((line for line in reversed(err.splitlines()) if "error" in line), "")  # when it failed else
    return Row("`jam up --rate 1e-7` (a simulator that cannot run)", "exit non-zero at once with the node's own error",
               f"exit {code} after {time.monotonic() - t0:.1f} s: {why[:140]}", code != 0 and bool(said), None, None)


def simulator_killed(out: Path) -> Row:
    code, r, _, _ = _up_with_kill(out, "lib/jam_sim/simulator")
    lost = bag_loss([out / "bag"], 2, 400)[0] if (out / "bag").exists() else None
    return Row("kill -9 of the simulator during `jam up --episodes 6 --record`",
               "exit 1 naming the simulator, with the summary of what ran; the bag keeps the episodes done",
               f"exit {code}: {str(r.get('error', ''))[:140]}", code == 1 and "simulator" in str(r.get("error", ""))
               and lost == 0, lost, None)


@contextlib.contextmanager
def _live(out: Path, episodes: int, record: bool = True, policy: str = ""):
    """The launcher's plan (recorder, agents) up, the simulator not yet started; the domain set."""
    from jam_sim.config import load_scenario
    from jam_training.live.launcher import System, on_domain, system_plan

    cfg = load_scenario(SCENARIO)
    plan = system_plan(cfg, SCENARIO, [], 0, episodes, policy, str(out / "bag") if record else "", run_dir=str(out))
    env = _env()
    system = System(plan, out / "logs", env)
    with on_domain(env["ROS_DOMAIN_ID"]):
        try:
            system.start_before_simulator(cfg.num_jammers)
            yield system, plan, cfg
        finally:
            system.stop_all()


def simulator_restarted(out: Path) -> Row:
    from jam_training.data.dataset import read_rollouts

    summaries, t0 = [], time.monotonic()
    with _live(out, 1) as (system, plan, cfg):
        sim = next(s for s in plan if s.executable == "simulator")
        for _ in range(2):  # the same simulator twice: both number their episode 0
            system.start(sim).wait(120)
            summaries.append(json.loads((out / "simulator.json").read_text()))
    batch, report = read_rollouts([out / "bag"], cfg, _shipped_input_dim(cfg))
    missed = [s["missed_commands"] for s in summaries]
    return Row("a simulator restarted with the same episode numbers (two runs of episode 0, agents up)",
               "the agents follow the new run id at once (no timeouts); the dataset keeps both episodes apart",
               f"missed {missed} in {time.monotonic() - t0:.0f} s; dataset: {report.line()}",
               missed == [[0, 0], [0, 0]] and report.runs == 2 and report.episodes_used == 2,
               bag_loss([out / "bag"], cfg.num_jammers, cfg.world.episode_steps)[0], None)


def swaps_under_load(out: Path, calls: int = 20) -> Row:
    from rclpy.serialization import deserialize_message

    from jam_agent.checkpoint import save_policy
    from jam_agent.policies import default_policy_path
    from jam_agent.team import make_actor
    from jam_bag import iter_messages, messages_recorded
    from jam_contract import codecs, topics
    from jam_interfaces.msg import DecisionRecord
    from jam_training.live.swap import all_swapped, swap_checked

    shipped, other = out / "shipped.safetensors", out / "other.safetensors"
    shutil.copy(default_policy_path(), shipped)
    burner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    ok = 0
    try:
        with _live(out, 0, policy=str(shipped)) as (system, plan, cfg):
            save_policy(other, make_actor(cfg, 7), cfg)
            system.start(next(s for s in plan if s.executable == "simulator"))
            _wait(lambda: messages_recorded(out / "bag") > 2000, 90)  # episodes under way
            active, expected = shipped, 0
            for k in range(calls):
                wanted = other if k % 2 == 0 else shipped
                if all_swapped(swap_checked(str(wanted), expected=cfg.num_jammers)):
                    ok += 1
                    expected, active = expected + (wanted != active), wanted  # after a failure: maybe no change
    finally:
        burner.kill()
        burner.wait()
    changes = []
    for w in range(2):
        rows = sorted((d.episode, d.step, d.policy_version) for d in (
            codecs.msg_to_decision(deserialize_message(data, DecisionRecord))
            for _, _, _, data in iter_messages(out / "bag", [topics.jammer_topic(w, topics.DECISION)])))
        changes.append([(e, t) for (e, t, v), (_, _, before) in zip(rows[1:], rows) if v != before])
    return Row(f"{calls} `jam swap` calls into a running, recorded system on a busy CPU",
               "each call swaps every agent at one step, or exits non-zero and changes nothing",
               f"{ok} of {calls} succeeded ({expected} changing the policy); policy changes in the bag at {len(changes[0])} / {len(changes[1])} "
               f"steps, {'the same' if changes[0] == changes[1] else 'DIFFERENT'} for both agents",
               changes[0] == changes[1] and len(changes[0]) == expected and ok >= calls * 3 // 4,
               bag_loss([out / "bag"], 2, 400)[0], None)


def hostile_bearings(out: Path) -> Row:
    from jam_agent.agent_core import AgentCore
    from jam_contract.records import Observation
    from jam_sim.config import load_scenario

    cfg = load_scenario(SCENARIO)
    core = AgentCore(cfg, 0, 0)

    def obs(episode, step):
        return Observation(episode, step, 0, 0.0, np.array([0.1, -0.2]), cfg.sensing.bearing_noise_std, 7)
    answered = [core.decide(o) is not None for o in (obs(0, 0), obs(2**32 - 1, 0), obs(0, 2**32 - 1), obs(0, 1))]
    return Row("one Bearings with episode 2**32-1, one with step 2**32-1, then the next real step",
               "both rejected and counted, never adopted; the next real step is answered",
               f"answered {answered}; rejected {core.rejected}", answered == [True, False, False, True], None, None)


def second_simulator(out: Path) -> Row:
    from jam_training.live.launcher import stop_group

    with _live(out, 0, record=False) as (system, plan, cfg):
        sim = next(s for s in plan if s.executable == "simulator")
        first = system.start(sim)
        try:
            time.sleep(2.0)
            t0 = time.monotonic()
            second = system.start(sim, {"summary_path": ""}, log_name="second_simulator.log")
            code = second.wait(60)
            said = [line for line in (out / "logs" / "second_simulator.log").read_text(errors="replace").splitlines()
                    if "FATAL" in line]
            running = first.poll() is None
        finally:
            stop_group(first)  # the launcher now knows only the second by that name
    return Row("a second simulator on the same domain", "the newcomer refuses, naming the other; the first goes on",
               f"exit {code} after {time.monotonic() - t0:.1f} s, first still running: {running}; "
               f"{said[0][-120:] if said else 'no FATAL line'}", code == 2 and running and bool(said), None, None)


def link_cut_past_lease(out: Path) -> Row:
    from jam_training.data.dataset import read_rollouts
    from jam_training.live.hosts import HostRun, HostsUnavailable, host_env, hosts, one_host_each

    try:
        with hosts(["sim", "a0", "a1"], net=206) as net:
            run = HostRun(out, host_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}), one_host_each(net), steps=1000)
            summary = run.with_cut(net["a0"], 26.0)
    except HostsUnavailable as err:
        return Row("a 26 s cut of one agent's host (network namespaces), past the DDS lease", "-",
                   f"not run: {err}", True)
    _, report = read_rollouts([out / "bag"], run.cfg, _shipped_input_dim(run.cfg))
    return Row("a 26 s cut of one agent's host (network namespaces), past the DDS lease",
               "beam held meanwhile; the recorder marks the gap; the episode is left out for it, counted",
               f"missed {summary['missed_commands']}; dataset: {report.line()}",
               report.left_out == {"with a recording gap (a publisher lost and found again)": 1} and
               summary["missed_commands"][1] == 0, bag_loss([out / "bag"], 2, 1000)[0],
               summary["missed_commands"][0] * 1.0)


def record_into_existing(out: Path) -> Row:
    (out / "bag").mkdir()
    (out / "bag" / "something").write_text("x")
    t0 = time.monotonic()
    code, _, err = _finish(_jam(["up", "--episodes", "1", "--record", str(out / "bag"), "--log-dir",
                                 str(out / "run")], _env()), 120)
    took = time.monotonic() - t0
    line = next((x for x in err.splitlines() if "exist" in x or "empty" in x), "")
    return Row("`jam up --record` into a non-empty directory", "exit non-zero within seconds, naming the cause",
               f"exit {code} after {took:.1f} s: {line[:140]}", code != 0 and took < 30 and bool(line), None, None)


def _synthetic_bag(path: Path, messages: int = 3000) -> None:
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from jam_bag import BagWriter

    with BagWriter(path, chunk_size=4096) as w:
        for i in range(messages):
            w.write("/x", serialize_message(String(data=str(i) * 10)), 1000 + i, msg_type="std_msgs/msg/String")


def recover_half_bag(out: Path) -> Row:
    from jam_bag import bag_info, recover

    _synthetic_bag(out / "bag")
    mcap = next((out / "bag").glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    (out / "bag" / "metadata.yaml").unlink()
    before = bag_info(out / "bag")["message_count"]
    size = mcap.stat().st_size
    r = recover(out / "bag")
    after = bag_info(out / "bag")
    kept = (out / "bag" / (mcap.name + ".unrecovered")).stat().st_size
    return Row("`jam bag recover` on a bag cut at half", "a finalized bag with every readable message; the original kept",
               f"{before} readable before, {after['message_count']} after (finalized {after['finalized']}); original "
               f"kept ({kept} of {size} bytes)", after["finalized"] and after["message_count"] >= before > 0
               and kept == size and r["message_count"] == after["message_count"], 0, None)


def latency_bounded(out: Path) -> Row:
    from jam_agent.agent_core import LATENCY_WINDOW, AgentCore
    from jam_sim.config import load_scenario

    core = AgentCore(load_scenario(SCENARIO), 0, 0)
    for i in range(100_000):
        core.latencies_ns.append(i)
    return Row("an agent's latency statistics after 100,000 decisions", f"a window of {LATENCY_WINDOW}, not a list",
               f"{len(core.latencies_ns)} kept", len(core.latencies_ns) == LATENCY_WINDOW, None, None)


# -- bad input ---------------------------------------------------------------------------------------
def _raises(what: str, action: Callable[[], object], errors: tuple, must_say: str) -> Row:
    try:
        action()
    except errors as err:
        text = str(err)
        return Row(what, f"a clear error naming {must_say!r}", f"{type(err).__name__}: {text[:150]}",
                   must_say.lower() in text.lower())
    except Exception as err:  # noqa: BLE001 - the point: anything else is a failure of the check
        return Row(what, f"a clear error naming {must_say!r}", f"unexpected {type(err).__name__}: {err}", False)
    return Row(what, f"a clear error naming {must_say!r}", "no error", False)


def bad_inputs(out: Path) -> list[Row]:
    from jam_agent.checkpoint import CheckpointError, load_policy, save_policy
    from jam_agent.policies import default_policy_path
    from jam_agent.team import make_actor
    from jam_bag import BagError, iter_messages
    from jam_contract import codecs
    from jam_contract.codecs import CodecError
    from jam_interfaces.msg import Bearings
    from jam_sim.config import ConfigError, load_scenario, parse_overrides

    cfg = load_scenario(SCENARIO)
    (out / "bad.yaml").write_text("world: [unclosed\n")
    (out / "random.mcap").write_bytes(os.urandom(4096))
    (out / "random.safetensors").write_bytes(os.urandom(4096))
    shipped = Path(default_policy_path())
    (out / "truncated.safetensors").write_bytes(shipped.read_bytes()[: shipped.stat().st_size // 2])
    save_policy(out / "two_vs_three.safetensors", make_actor(load_scenario("paper_2v3"), 0), load_scenario("paper_2v3"))
    _synthetic_bag(out / "cut")
    mcap = next((out / "cut").glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size * 2 // 3])
    it = iter_messages(out / "cut")
    read = sum(1 for _ in it)
    bearings = Bearings(bearings=[0.1, 0.2, 0.3], beam_angle=0.0)
    nan_beam = Bearings(bearings=[0.1, 0.2], beam_angle=math.nan)
    return [
        _raises("a malformed YAML scenario file", lambda: load_scenario(str(out / "bad.yaml")), (ConfigError,),
                "bad.yaml"),
        _raises("an override with NaN (beam.beamwidth_deg=nan)",
                lambda: load_scenario(SCENARIO, parse_overrides(["beam.beamwidth_deg=nan"]), override_source="--set"),
                (ConfigError,),
                "beamwidth_deg"),
        _raises("an unknown field (world.no_such_field=1)",
                lambda: load_scenario(SCENARIO, parse_overrides(["world.no_such_field=1"]), override_source="--set"),
                (ConfigError,),
                "no_such_field"),
        Row("a bag cut at two thirds (no metadata.yaml)", "read up to the cut, marked truncated",
            f"{read} messages read, truncated {it.truncated}, {it.dropped_bytes} bytes dropped", it.truncated and read > 0),
        _raises("a file of random bytes as a bag", lambda: list(iter_messages(out / "random.mcap")), (BagError,),
                "not an MCAP file"),
        _raises("a checkpoint of random bytes", lambda: load_policy(str(out / "random.safetensors"), cfg),
                (CheckpointError,), "random.safetensors"),
        _raises("a checkpoint cut at half", lambda: load_policy(str(out / "truncated.safetensors"), cfg),
                (CheckpointError,), "truncated.safetensors"),
        _raises("a checkpoint of another scenario (2v3 into 2v2)",
                lambda: load_policy(str(out / "two_vs_three.safetensors"), cfg), (CheckpointError,), "adversaries"),
        _raises("a Bearings with 3 bearings for 2 adversaries", lambda: codecs.msg_to_observation(bearings, 2),
                (CodecError,), "bearings has 3 entries"),
        _raises("a Bearings with a NaN beam angle", lambda: codecs.msg_to_observation(nan_beam, 2), (CodecError,),
                "beam_angle"),
    ]


CHECKS = [
    Check("1", "agent killed", agent_killed, False),
    Check("2", "simulator cannot run", simulator_fails, True),
    Check("2", "simulator killed", simulator_killed, False),
    Check("3", "simulator restarted", simulator_restarted, False),
    Check("4", "recorder killed", recorder_killed, False),
    Check("5", "swaps under load", swaps_under_load, False),
    Check("6", "hostile episode and step", hostile_bearings, True),
    Check("7", "second simulator", second_simulator, False),
    Check("8", "link cut past the lease", link_cut_past_lease, False),
    Check("9", "record into a non-empty directory", record_into_existing, True),
    Check("10", "recover a half bag", recover_half_bag, True),
    Check("11", "latency statistics bounded", latency_bounded, True),
]


def run_checks(quick: bool = False, log=lambda s: print(s, file=sys.stderr, flush=True)) -> list[tuple[str, Row]]:
    """[(number, Row)] for every check (quick: the fast ones), then every bad input."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="jam_reliability_") as tmp:
        for k, check in enumerate(c for c in CHECKS if c.quick or not quick):
            out = Path(tmp) / f"check{k}"
            out.mkdir()
            t0 = time.monotonic()
            try:
                row = check.run(out)
            except Exception as err:  # noqa: BLE001 - a check that breaks is a failed row, not a lost report
                row = Row(check.name, "-", f"the check failed: {type(err).__name__}: {err}", False)
            log(f"  [{'ok' if row.ok else 'FAILED'}] {check.number}. {row.check} ({time.monotonic() - t0:.0f} s)")
            rows.append((check.number, row))
        bad = Path(tmp) / "bad_input"
        bad.mkdir()
        rows += [("input", row) for row in bad_inputs(bad)]
        for _, row in rows:  # the page names files by what they are, not by this run's temporary directory
            row.observed = row.observed.replace(tmp, "<tmp>")
    return rows


def _cell(value, fmt: str = "{}") -> str:
    return "-" if value is None else fmt.format(value)


def reliability_page(rows: list[tuple[str, Row]], seconds: float, quick: bool) -> str:
    lines = ["# Reliability: faults and bad input", "",
             f"Generated by `jam report reliability{' --quick' if quick else ''}` in {seconds / 60:.1f} min "
             f"({time.strftime('%Y-%m-%d')}); every row is run for real (live nodes in their own processes, the "
             "bag, checkpoint and config code). Numbers 1-11 are the faults of the reliability issue. Messages "
             "lost: in episodes the bags hold complete (START and END), a message missing from a simulator topic "
             "at some step, or a decision without its command (or the reverse). Time to recover: the longest "
             "silence of the affected stream (agent kill: its decisions; recorder kill: between its two bags; "
             "link cut: the steps held).", "",
             "| # | fault or input | expected | observed | messages lost in completed episodes | time to recover | "
             "result |", "|---|---|---|---|---|---|---|"]
    for number, r in rows:
        observed = r.observed.replace("|", "/").replace("\n", " ")
        lines.append(f"| {number} | {r.check} | {r.expected} | {observed} | {_cell(r.lost)} | "
                     f"{_cell(r.recover_s, '{:.1f} s')} | {'ok' if r.ok else '**FAILED**'} |")
    failed = sum(not r.ok for _, r in rows)
    lines += ["", f"{len(rows) - failed} of {len(rows)} rows as expected."]
    return "\n".join(lines) + "\n"
