"""`jam up`: the live system as separate OS processes, found through the ament index.

The plan (which nodes, namespaces and parameters) is data, shared with the XML launch file test,
so `jam up` and `ros2 launch jam_training jam_system.launch.xml` start the same system.
"""
from __future__ import annotations

import contextlib
import ctypes
import json
import os
import re
import shutil
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from jam_contract import topics
from jam_sim.config import ScenarioConfig

from .lifecycle import AnotherSystemError, activate_lifecycle_nodes, deactivate_lifecycle_nodes
from .supervisor import (RestartPolicy, StartupError, Supervisor, UpError, describe_exit, log_errors,
                         output_dir_problem)


@dataclass
class NodeSpec:
    package: str
    executable: str
    name: str
    namespace: str = "/"
    parameters: dict = field(default_factory=dict)

    @property
    def fully_qualified_name(self) -> str:
        return f"{self.namespace.rstrip('/')}/{self.name}"

    def command(self, params_file: Optional[Path] = None, overrides: Optional[dict] = None) -> list[str]:
        """What `ros2 run` would execute; the parameters come from ``params_file`` (write_params_file),
        then ``overrides`` (``-p name:=value`` after the file: they win)."""
        from ament_index_python.packages import get_package_prefix

        exe = Path(get_package_prefix(self.package)) / "lib" / self.package / self.executable
        if not exe.exists():
            raise FileNotFoundError(f"{exe} not found: run scripts/setup.sh")
        args = [str(exe), "--ros-args", "-r", f"__node:={self.name}"]
        if self.namespace != "/":
            args += ["-r", f"__ns:={self.namespace}"]
        if params_file is not None:
            args += ["--params-file", str(params_file)]
        for name, value in (overrides or {}).items():
            args += ["-p", f"{name}:={json.dumps(value)}"]
        return args


def write_params_file(plan: list[NodeSpec], path: Path) -> Path:
    """Every node's parameters in one ROS 2 parameters file (YAML keyed by node name): typed
    values, no shell quoting."""
    import yaml

    # a JSON round trip: every node gets its own copy of shared lists (rcl's parser refuses YAML aliases)
    content = {spec.fully_qualified_name: {"ros__parameters": json.loads(json.dumps(spec.parameters))}
               for spec in plan}
    path = Path(path)
    path.write_text(yaml.safe_dump(content, sort_keys=False))
    return path


def system_plan(cfg: ScenarioConfig, scenario: str, overrides: list[str], seed: int, episodes: int,
                policy: str = "", record: str = "", mode: str = "lockstep", rate: float = 10.0,
                action_mode: str = "auto", command_timeout: float = 1.0,
                run_dir: Optional[str] = None, first_episode: int = 0,
                flush_interval: float = 1.0) -> list[NodeSpec]:
    """Recorder (optional), one agent per jammer, and the simulator.  The recorder ends its MCAP
    chunk every ``flush_interval`` s, so a SIGKILL loses at most that much (0 = only at chunk size).
    ``action_mode``: the agents' (auto: as the policy file recommends)."""
    ov = [o for o in overrides if o] or [""]
    plan: list[NodeSpec] = []
    if record:
        typed = [f"{t}:{type_name}" for t, type_name in topics.system_topic_types(cfg.num_jammers).items()]
        plan.append(NodeSpec("jam_bag", "recorder", "recorder", "/",
                             {"output": record, "topics": typed, "flush_interval": float(flush_interval)}))
    for w in range(cfg.num_jammers):
        # autostart false: jam up configures and activates the agents through their lifecycle services
        params = {"scenario": scenario, "overrides": ov, "seed": seed, "policy_path": policy,
                  "action_mode": action_mode, "autostart": False}
        if run_dir:
            params["stats_path"] = f"{run_dir}/agent_{w}.json"
        plan.append(NodeSpec("jam_agent", "agent", "agent", topics.jammer_namespace(w), params))
    sim = {"scenario": scenario, "overrides": ov, "seed": seed, "episodes": episodes, "mode": mode, "rate": rate,
           "command_timeout": command_timeout}
    if first_episode:
        sim["first_episode"] = first_episode
    sim["wait_for_recorder"] = bool(record)
    if run_dir:
        sim["summary_path"] = f"{run_dir}/simulator.json"
    plan.append(NodeSpec("jam_sim", "simulator", "simulator", "/", sim))
    return plan


def _die_with_parent():
    # If `jam up` itself is killed, its children get SIGTERM instead of lingering.
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def stop_group(p: subprocess.Popen, sig=signal.SIGINT, timeout: float = 15.0) -> int:
    """Signal a child's process group, wait, then SIGKILL whatever is left of the group."""
    if p.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, sig)
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(5)
    # children of the group (e.g. after the bootstrapper's re-exec) must not outlive it
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(p.pid, signal.SIGKILL)
    return p.returncode


class System:
    """Starts a plan's processes, waits for them, and stops them in order (finalizing the bag)."""

    def __init__(self, plan: list[NodeSpec], log_dir: Path, env: Optional[dict] = None):
        self.plan = plan
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = dict(env or os.environ)
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}  # each node's current log (a restart gets <key>.<n>.log)
        self.params_file = write_params_file(plan, self.log_dir / "params.yaml")
        self.namesakes_seen = False  # another system's nodes of the same names on the domain

    @staticmethod
    def key(spec: NodeSpec) -> str:
        return f"{spec.namespace.strip('/') or 'root'}.{spec.name}"

    def start(self, spec: NodeSpec, overrides: Optional[dict] = None, log_name: str = "") -> subprocess.Popen:
        key = self.key(spec)
        self.logs[key] = self.log_dir / (log_name or f"{key}.log")
        log = open(self.logs[key], "wb")
        p = subprocess.Popen(spec.command(self.params_file, overrides), env=self.env, stdout=log,
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
                             preexec_fn=_die_with_parent)
        log.close()  # the child has its own descriptor
        self.procs[key] = p
        return p

    def dead(self) -> list[str]:
        return [k for k, p in self.procs.items() if p.poll() is not None]

    def failure(self, key: str) -> str:
        """Why the node ``key`` exited: its exit status and the last error lines of its log."""
        return describe_exit(key, self.procs[key].returncode, self.logs.get(key))

    def stop(self, key: str, sig=signal.SIGINT, timeout: float = 15.0) -> Optional[int]:
        p = self.procs.get(key)
        return None if p is None else stop_group(p, sig, timeout)

    def start_agents(self, timeout: float = 60.0) -> None:
        """Start the plan's agents (autostart false) and take each to ``active`` through its
        lifecycle services: configure loads and checks the policy, activate subscribes."""
        agents = [s for s in self.plan if s.executable == "agent"]
        for s in agents:
            self.start(s)
        try:
            activate_lifecycle_nodes([s.fully_qualified_name for s in agents], timeout,
                                     dead=self.dead, log_dir=self.log_dir)
        except AnotherSystemError as err:
            self.namesakes_seen = True  # stop_all must not deactivate by name: the other system's agents too
            raise StartupError(str(err)) from None
        except RuntimeError as err:  # name the cause: a dead node's exit, or what a refusing agent logged
            if self.dead():
                raise StartupError(self._why(str(err))) from None
            said = [f"{self.key(s)}: {line}" for s in agents for line in log_errors(self.logs.get(self.key(s)))]
            raise StartupError("; ".join([str(err)] + said)) from None

    def start_before_simulator(self, num_jammers: int, timeout: float = 60.0) -> None:
        """Recorder (if planned) until it subscribes to every topic, the agents, then - when
        recording - until the recorder is matched with every agent: only then may a simulator start."""
        recorder = next((s for s in self.plan if s.executable == "recorder"), None)
        if recorder is not None:
            self.start(recorder)
            if not self.recorder_subscribed(timeout):
                raise StartupError(self._why("the recorder did not subscribe to every topic"))
        self.start_agents(timeout)
        if recorder is not None and not self.recorder_matched(num_jammers, timeout):
            raise StartupError(self._why("the recorder was not matched with every agent"))

    def recorder_subscribed(self, timeout: float) -> bool:
        recorder = next(s for s in self.plan if s.executable == "recorder")
        wanted = [t.split(":", 1)[0] for t in recorder.parameters["topics"]]
        return wait_for_subscriptions("recorder", wanted, timeout, dead=self.dead)

    def recorder_matched(self, num_jammers: int, timeout: float, with_simulator: bool = False) -> bool:
        """The agents' records must not be lost either: the recorder matched with each of their
        publishers (and, for a recorder restarted mid-run, with every one of the simulator's)."""
        wanted = [topics.jammer_topic(w, t) for w in range(num_jammers) for t in (topics.DECISION, topics.BEAM_COMMAND)]
        if with_simulator:
            wanted = list(topics.system_topic_types(num_jammers))
        return wait_for_recorder_ready(wanted, timeout, dead=self.dead)

    def _why(self, what: str) -> str:
        dead = self.dead()
        if dead:  # a node that exited says why in its log
            return "; ".join(self.failure(k) for k in dead)
        return f"{what}; see {self.log_dir}"

    def stop_all(self) -> None:
        """Simulator first (ends the episode, writes its summary); then the agents, deactivated first
        so that their last records reach the recorder (a signal leaves a node no time to wait for
        acknowledgements); the recorder last."""
        simulators = [k for k in self.procs if "simulator" in k]
        rest = sorted((k for k in self.procs if k not in simulators), key=lambda k: "recorder" in k)
        for key in simulators:
            self.stop(key)
        if any("recorder" in k and self.procs[k].poll() is None for k in rest) and not self.namesakes_seen:
            self.deactivate_agents()
        for key in rest:
            self.stop(key)

    def deactivate_agents(self, timeout: float = 10.0) -> list[str]:
        """Deactivate the running agents; what failed (an agent that does not answer, or is not
        active, is then stopped anyway)."""
        agents = {self.key(s): s.fully_qualified_name for s in self.plan if s.executable == "agent"}
        running = [k for k in agents if k in self.procs and self.procs[k].poll() is None]
        if not running:
            return []
        return deactivate_lifecycle_nodes([agents[k] for k in running], timeout, log_dir=self.log_dir,
                                          dead=lambda: [k for k in running if self.procs[k].poll() is not None])


def wait_for_subscriptions(node_name: str, wanted: list[str], timeout: float, dead=lambda: []) -> bool:
    """Until the node ``node_name`` (root namespace) subscribes to every topic in ``wanted``; False
    after ``timeout``, or at once when ``dead()`` names a process that has exited."""
    from jam_contract.executors import private_node

    with private_node("jam_up_observer") as (node, _):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not dead():
            with contextlib.suppress(Exception):
                subs = {t for t, _ in node.get_subscriber_names_and_types_by_node(node_name, "/")}
                if all(t in subs for t in wanted):
                    return True
            time.sleep(0.1)
        return False


def recorder_hears(ready_message: str, topics_wanted: list[str]) -> bool:
    """Whether the recorder's ~/ready answer has a publisher matched on every topic wanted."""
    from jam_bag.recorder import NO_PUBLISHER_YET

    unheard = ready_message.partition(NO_PUBLISHER_YET)[2].split(", ")
    return not set(topics_wanted) & set(unheard)


def wait_for_recorder_ready(wanted_publishers: list[str], timeout: float, dead=lambda: []) -> bool:
    """Until every topic in ``wanted_publishers`` has a publisher and the recorder (its ~/ready
    service) reports each discovered publisher matched with its subscription, and a publisher
    matched on each wanted topic: a restarted recorder that has not discovered the simulator yet
    has nothing unmatched either (False as wait_for_subscriptions)."""
    from std_srvs.srv import Trigger

    from jam_contract.executors import private_node

    with private_node("jam_up_ready_probe", "events") as (node, executor):
        client = node.create_client(Trigger, "/recorder/ready")
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not dead():
            if all(node.count_publishers(t) > 0 for t in wanted_publishers) and client.service_is_ready():
                fut = client.call_async(Trigger.Request())
                executor.spin_until_future_complete(fut, timeout_sec=2.0)
                answer = fut.result() if fut.done() else None
                if answer is not None and answer.success and recorder_hears(answer.message, wanted_publishers):
                    return True
            time.sleep(0.1)
        return False


def up_table(result: dict) -> dict:
    """`jam up`'s table of a run's result (also after a failure: what ran): jamming, episodes done,
    misses, restarts per node, bags, and each agent's decisions, policy, latency."""
    keys = ("leader_jammed_pct", "follower_jammed_pct", "all_jammed_pct", "mean_episode_reward", "episodes_completed",
            "steps", "missed_commands", "bags")
    out = {("episodes" if k == "episodes_completed" else k): result[k] for k in keys if k in result}
    out.update({f"restarts.{k}": n for k, n in result.get("restarts", {}).items()})
    for a in result.get("agents", []):
        out[f"{a['agent']}.decisions"] = a["decisions"]
        out[f"{a['agent']}.policy"] = a["policy_version"]
        out[f"{a['agent']}.latency_p99_ms"] = a["latency_ms"]["p99"]
    return {k: (str(v) if isinstance(v, list) else v) for k, v in out.items()}


def up_summary(result: dict) -> str:
    """One line: episodes done, missed commands, restarts per node, bags (every exit path prints it)."""
    restarts = ", ".join(f"{k} {n}" for k, n in result.get("restarts", {}).items()) or "none"
    bags = ", ".join(result.get("bags", [])) or "none"
    how = " (interrupted)" if result.get("interrupted") else " (failed)" if result.get("error") else ""
    return (f"{result.get('episodes_completed', 0)} episode(s) done{how}; missed commands "
            f"{result.get('missed_commands', 'unknown')}; restarts: {restarts}; bags: {bags}")


@contextlib.contextmanager
def on_domain(domain_id: str):
    """This process's own graph probes (start-up, swap) on ``domain_id`` meanwhile: they read
    ROS_DOMAIN_ID from the environment, as the nodes a System starts do from theirs."""
    saved = os.environ.get("ROS_DOMAIN_ID")
    os.environ["ROS_DOMAIN_ID"] = domain_id
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop("ROS_DOMAIN_ID", None)
        else:
            os.environ["ROS_DOMAIN_ID"] = saved


class _PrivateClient:
    """A client node of jam up's own, made once (connect) and kept, so that discovery has found the
    services it calls before they are needed."""
    node_name = "jam_up"

    def __init__(self):
        self._node = None

    def connect(self) -> None:
        from jam_contract.executors import private_node

        if self._node is None:
            self._context = private_node(self.node_name)
            self._node, self._executor = self._context.__enter__()
            self._create_clients()

    def _create_clients(self) -> None:
        """Create the clients on self._node."""

    def _result(self, future, timeout: float = 2.0):
        self._executor.spin_until_future_complete(future, timeout_sec=timeout)
        return future.result() if future.done() else None

    def close(self) -> None:
        if self._node is not None:
            self._context.__exit__(None, None, None)
            self._node = None


class SimulatorHold(_PrivateClient):
    """Pauses and resumes the simulator through its ~/pause service (jam up holds the run while it
    restarts a dead recorder)."""
    node_name = "jam_up_hold"

    def _create_clients(self) -> None:
        from std_srvs.srv import SetBool

        self._client = self._node.create_client(SetBool, "/simulator/pause")

    def __call__(self, paused: bool) -> bool:
        """Whether the simulator answered (a busy machine may take seconds: 5 s each to find the
        service and for the answer)."""
        from std_srvs.srv import SetBool

        self.connect()
        if not self._client.wait_for_service(timeout_sec=5.0):
            return False
        answer = self._result(self._client.call_async(SetBool.Request(data=paused)), timeout=5.0)
        return answer is not None and answer.success


class TeamPolicy(_PrivateClient):
    """The policy file agents act with now, from their policy_path parameters (a committed `jam swap`
    sets it): what a restarted agent must load to act as its team does.  None if they differ or do
    not answer.  ``agents``: every agent's node name, whose parameter clients connect() makes."""
    node_name = "jam_up_policy"

    def __init__(self, agents: list[str]):
        super().__init__()
        self.agents = list(agents)

    def _create_clients(self) -> None:
        from rclpy.parameter_client import AsyncParameterClient

        self._clients = {name: AsyncParameterClient(self._node, name) for name in self.agents}

    def __call__(self, agents: list[str]) -> Optional[str]:
        from .swap import read_policy_path

        self.connect()
        paths = set()
        for name in agents:
            path = read_policy_path(self._clients[name], self._executor, 5.0)
            if path is None:
                return None
            paths.add(path)
        return paths.pop() if len(paths) == 1 else None


class ScratchRunDir:
    """A run directory for a run_up whose logs matter only if it fails (`jam eval --live`, the ros
    benchmark): kept when run_up raised UpError, whose message names the logs in it, or when the
    caller sets ``keep``; removed on leaving the block otherwise."""

    def __init__(self, prefix: str):
        self.path = Path(tempfile.mkdtemp(prefix=prefix))
        self.keep = False

    def __enter__(self) -> "ScratchRunDir":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if not (self.keep or isinstance(exc, UpError)):
            shutil.rmtree(self.path, ignore_errors=True)
        return False


def check_up_arguments(cfg: ScenarioConfig, policy: str, record: str) -> None:
    """`jam up`'s refusals that need no process: ConfigError for a policy file that cannot be read or
    does not fit ``cfg``, and for a --record directory the recorder would refuse (as `jam swap`
    checks its file), instead of starting every node and failing seconds later."""
    from jam_agent.checkpoint import CheckpointError, check_compatible, read_metadata
    from jam_sim.config import ConfigError

    if policy:
        try:
            check_compatible(read_metadata(policy), cfg, source=f"--policy {policy}")
        except CheckpointError as err:
            raise ConfigError(str(err)) from None
    if record and (problem := output_dir_problem(Path(record))):
        raise ConfigError(f"--record {problem}")


def default_log_dir() -> Path:
    """A new directory for a run's node logs and summaries without --log-dir: beside ROS 2's own logs
    (ROS_LOG_DIR, else ROS_HOME/log, else ~/.ros/log), where ros2 launch keeps a run's logs too."""
    base = Path(os.environ.get("ROS_LOG_DIR") or Path(os.environ.get("ROS_HOME") or "~/.ros") / "log").expanduser()
    prefix = f"jam_up_{time.strftime('%Y-%m-%d-%H-%M-%S')}_"
    try:
        base.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=prefix, dir=base))
    except OSError:  # not writable here: the temporary directory, as before
        return Path(tempfile.mkdtemp(prefix=prefix))


def run_up(cfg: ScenarioConfig, scenario: str, overrides: list[str], seed: int, episodes: int, policy: str,
           record: str, mode: str, rate: float, action_mode: str = "auto", log_dir: Optional[str] = None,
           progress=None, flush_interval: float = 1.0, restart_policy: Optional[RestartPolicy] = None,
           warn=None, first_episode: int = 0, scratch: bool = False) -> dict:
    """Run the live system, supervised (supervisor.Supervisor: a dead agent or recorder is restarted);
    returns the simulator's summary plus the agents' stats, ``restarts`` per node, the deaths seen
    (``node_failures``) and ``bags``; ``warn`` (default ``progress``) is told of every death and restart;
    ``scratch``: the log directory is a ScratchRunDir's (progress says it goes after a good run).
    UpError (its ``result`` the same summary, with ``error``) when the system does not come up, the
    simulator fails or stops early, or a node is out of restarts."""
    warn = warn or progress
    run_dir = Path(log_dir) if log_dir else default_log_dir()
    run_dir.mkdir(parents=True, exist_ok=True)
    for stale in ["simulator.json"] + [f"agent_{w}.json" for w in range(cfg.num_jammers)]:
        (run_dir / stale).unlink(missing_ok=True)  # a reused --log-dir: only this run's summaries count
    record = record and str(Path(record).resolve())
    try:
        plan = system_plan(cfg, scenario, overrides, seed, episodes, policy, record, mode, rate, action_mode,
                           run_dir=str(run_dir), flush_interval=flush_interval, first_episode=first_episode)
    except BaseException:
        if not log_dir and not any(run_dir.iterdir()):  # ours, and nothing was started to log in it
            run_dir.rmdir()
        raise
    system = System(plan, run_dir / "logs")
    hold = SimulatorHold()
    team_policy = TeamPolicy([s.fully_qualified_name for s in plan if s.executable == "agent"])
    supervisor = Supervisor(system, restart_policy or RestartPolicy(), warn, hold=hold,
                            recorder_ready=lambda: system.recorder_subscribed(30.0) and
                            system.recorder_matched(cfg.num_jammers, 30.0, with_simulator=True),
                            team_policy=team_policy)
    interrupted = {"sig": None}

    def on_signal(signum, frame):
        interrupted["sig"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    error, sim_code = None, None
    try:
        if record and (problem := output_dir_problem(Path(record))):
            raise StartupError(problem)
        system.start_before_simulator(cfg.num_jammers)
        sim = system.start(next(s for s in plan if s.executable == "simulator"))
        if record:
            hold.connect()
        team_policy.connect()  # now: its clients have found the agents' services before a restart asks
        if progress:
            progress(f"started {len(system.procs)} processes; logs in {run_dir / 'logs'}"
                     + (" (kept only if the run fails)" if scratch else ""))
        while (sim_code := sim.poll()) is None and interrupted["sig"] is None:
            if (error := supervisor.check()) is not None:
                break
            time.sleep(0.1)
    except StartupError as err:
        error = f"start-up failed: {err}"
    finally:
        hold.close()
        team_policy.close()
        system.stop_all()
        for s, h in old.items():
            signal.signal(s, h)
    result = _collect(run_dir, system, supervisor, interrupted["sig"] is not None)
    if result.get("summary_from_log") and warn:
        warn(f"the simulator wrote no summary (exit code {result['exit_codes'].get('root.simulator')}): "
              f"episodes and missed commands are from its log, {system.logs.get('root.simulator')}")
    if error is None and sim_code is not None and (sim_code != 0 or result.get("aborted", True)):
        error = (describe_exit("simulator", sim_code, system.logs.get("root.simulator")) if sim_code != 0 else
                 f"the simulator stopped before its episodes were done; see {system.logs.get('root.simulator')}")
    if error is not None:
        result["error"] = error
        raise UpError(error, result)
    return result


def episodes_from_log(log: str) -> dict:
    """A simulator's record in its log, for a run whose summary it did not write: the episodes done
    (one "episode N done: ..." line each) and the missed commands of the last (they are cumulative)."""
    done = [line for line in log.splitlines() if " done: leader " in line]
    result: dict = {"episodes_completed": len(done), "summary_from_log": True}
    for line in reversed(done):  # the last whole line (a kill can cut the last one short)
        if missed := re.search(r"missed commands \[([\d, ]*)\]$", line):
            result["missed_commands"] = [int(n) for n in missed.group(1).split(",") if n.strip()]
            break
    return result


def _collect(run_dir: Path, system: System, supervisor: Supervisor, interrupted: bool) -> dict:
    """The run's summary: the simulator's (if it wrote one), the agents' stats, restarts and bags."""
    summary_file = run_dir / "simulator.json"
    result: dict = json.loads(summary_file.read_text()) if summary_file.exists() else {}
    if "episodes_completed" not in result:  # no summary (a killed simulator): what its log says
        with contextlib.suppress(OSError, TypeError):
            result |= episodes_from_log(Path(system.logs.get("root.simulator")).read_text(errors="replace"))
    result.setdefault("episodes_completed", 0)
    result["agents"] = [json.loads(f.read_text()) for f in sorted(run_dir.glob("agent_*.json"))]
    result["interrupted"] = interrupted
    result["run_dir"] = str(run_dir)
    result["restarts"] = dict(supervisor.restarts)
    result["node_failures"] = list(supervisor.failures)
    if supervisor.bags and "root.recorder" in system.procs:  # the recorder did start: every bag it wrote
        result["bag"] = supervisor.bags[0]
        result["bags"] = list(supervisor.bags)
    result["exit_codes"] = {k: p.returncode for k, p in system.procs.items()}
    return result
