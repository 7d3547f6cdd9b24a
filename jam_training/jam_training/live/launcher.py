"""`jam up`: the live system as separate OS processes, found through the ament index.

The plan (which nodes, namespaces and parameters) is data, shared with the XML launch file test,
so `jam up` and `ros2 launch jam_training jam_system.launch.xml` start the same system.
"""
from __future__ import annotations

import contextlib
import ctypes
import json
import os
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from jam_contract import topics
from jam_sim.config import ScenarioConfig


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

    def command(self, params_file: Optional[Path] = None) -> list[str]:
        """What `ros2 run` would execute; the parameters come from ``params_file`` (write_params_file)."""
        from ament_index_python.packages import get_package_prefix

        exe = Path(get_package_prefix(self.package)) / "lib" / self.package / self.executable
        if not exe.exists():
            raise FileNotFoundError(f"{exe} not found: run scripts/setup.sh")
        args = [str(exe), "--ros-args", "-r", f"__node:={self.name}"]
        if self.namespace != "/":
            args += ["-r", f"__ns:={self.namespace}"]
        if params_file is not None:
            args += ["--params-file", str(params_file)]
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
                deterministic: bool = False, command_timeout: float = 1.0,
                run_dir: Optional[str] = None, first_episode: int = 0) -> list[NodeSpec]:
    """Recorder (optional), one agent per jammer, and the simulator."""
    ov = [o for o in overrides if o] or [""]
    plan: list[NodeSpec] = []
    if record:
        typed = [f"{t}:{type_name}" for t, type_name in topics.system_topic_types(cfg.num_jammers).items()]
        plan.append(NodeSpec("jam_bag", "recorder", "recorder", "/", {"output": record, "topics": typed}))
    for w in range(cfg.num_jammers):
        # autostart false: jam up configures and activates the agents through their lifecycle services
        params = {"scenario": scenario, "overrides": ov, "seed": seed, "policy_path": policy,
                  "deterministic": deterministic, "autostart": False}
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
        self.params_file = write_params_file(plan, self.log_dir / "params.yaml")

    def start(self, spec: NodeSpec) -> subprocess.Popen:
        key = f"{spec.namespace.strip('/') or 'root'}.{spec.name}"
        log = open(self.log_dir / f"{key}.log", "wb")
        p = subprocess.Popen(spec.command(self.params_file), env=self.env, stdout=log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, start_new_session=True, preexec_fn=_die_with_parent)
        self.procs[key] = p
        return p

    def stop(self, key: str, sig=signal.SIGINT, timeout: float = 15.0) -> Optional[int]:
        p = self.procs.get(key)
        return None if p is None else stop_group(p, sig, timeout)

    def start_agents(self, timeout: float = 60.0) -> None:
        """Start the plan's agents (autostart false) and take each to ``active`` through its
        lifecycle services: configure loads and checks the policy, activate subscribes."""
        agents = [s for s in self.plan if s.executable == "agent"]
        for s in agents:
            self.start(s)
        activate_lifecycle_nodes([s.fully_qualified_name for s in agents], timeout,
                                 dead=lambda: [k for k, p in self.procs.items() if p.poll() is not None],
                                 log_dir=self.log_dir)

    def start_before_simulator(self, num_jammers: int, timeout: float = 60.0) -> None:
        """Recorder (if planned) until it subscribes to every topic, the agents, then - when
        recording - until the recorder is matched with every agent: only then may a simulator start."""
        recorder = next((s for s in self.plan if s.executable == "recorder"), None)
        if recorder is not None:
            self.start(recorder)
            wanted = [t.split(":", 1)[0] for t in recorder.parameters["topics"]]
            if not wait_for_subscriptions("recorder", wanted, timeout):
                raise RuntimeError(f"the recorder did not subscribe to every topic; see {self.log_dir}")
        self.start_agents(timeout)
        if recorder is not None:  # the agents' decision records must not be lost either
            decisions = [topics.jammer_topic(w, topics.DECISION) for w in range(num_jammers)]
            if not wait_for_recorder_ready(decisions, timeout):
                raise RuntimeError(f"the recorder was not matched with every agent; see {self.log_dir}")

    def stop_all(self) -> None:
        # simulator first (ends the episode, writes its summary), then agents, recorder last
        order = sorted(self.procs, key=lambda k: (0 if "simulator" in k else 2 if "recorder" in k else 1))
        for key in order:
            self.stop(key)


def activate_lifecycle_nodes(names: list[str], timeout: float, dead=lambda: [], log_dir: Path = Path(".")) -> None:
    """Configure, then activate, every lifecycle node in ``names`` through its standard services
    (``<node>/change_state``), and check that each reports ``active`` (``<node>/get_state``).
    RuntimeError naming the node when one does not come up, refuses a transition, or dies
    (``dead()``: the processes that have exited)."""
    import rclpy
    from lifecycle_msgs.msg import State, Transition
    from lifecycle_msgs.srv import ChangeState, GetState
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node("jam_up_lifecycle", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    deadline = time.monotonic() + timeout

    def call(client, request, what: str):
        while not client.wait_for_service(timeout_sec=0.2):
            if dead():
                raise RuntimeError(f"{', '.join(dead())} exited before {what}; see its log in {log_dir}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"no {client.srv_name} service within {timeout:.0f} s; see {log_dir}")
        future = client.call_async(request)
        while not future.done():  # a configure loads the policy and compiles kernels: seconds
            executor.spin_once(timeout_sec=0.2)
            if dead() or time.monotonic() > deadline:
                why = f"{', '.join(dead())} exited" if dead() else "no answer"
                raise RuntimeError(f"{client.srv_name} ({what}): {why}; see {log_dir}")
        return future.result()

    try:
        change = {n: node.create_client(ChangeState, f"{n}/change_state") for n in names}
        for transition, label in ((Transition.TRANSITION_CONFIGURE, "configure"),
                                  (Transition.TRANSITION_ACTIVATE, "activate")):
            for name, client in change.items():
                if not call(client, ChangeState.Request(transition=Transition(id=transition)), label).success:
                    raise RuntimeError(f"{name} refused to {label}; its log in {log_dir} says why")
        for name in names:
            state = call(node.create_client(GetState, f"{name}/get_state"), GetState.Request(), "get_state")
            if state.current_state.id != State.PRIMARY_STATE_ACTIVE:
                raise RuntimeError(f"{name} is {state.current_state.label}, not active; see {log_dir}")
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def wait_for_subscriptions(node_name: str, wanted: list[str], timeout: float) -> bool:
    """Until the node ``node_name`` (root namespace) subscribes to every topic in ``wanted``."""
    import rclpy
    from rclpy.node import Node

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node("jam_up_observer", context=ctx)
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with contextlib.suppress(Exception):
                subs = {t for t, _ in node.get_subscriber_names_and_types_by_node(node_name, "/")}
                if all(t in subs for t in wanted):
                    return True
            time.sleep(0.1)
        return False
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def wait_for_recorder_ready(wanted_publishers: list[str], timeout: float) -> bool:
    """Until every topic in ``wanted_publishers`` has a publisher and the recorder (its ~/ready
    service) reports each discovered publisher matched with its subscription."""
    import rclpy
    from rclpy.node import Node
    from std_srvs.srv import Trigger

    from jam_contract.executors import make_executor

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node("jam_up_ready_probe", context=ctx)
    executor = make_executor(context=ctx)
    executor.add_node(node)
    client = node.create_client(Trigger, "/recorder/ready")
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(node.count_publishers(t) > 0 for t in wanted_publishers) and client.service_is_ready():
                fut = client.call_async(Trigger.Request())
                executor.spin_until_future_complete(fut, timeout_sec=2.0)
                if fut.done() and fut.result() is not None and fut.result().success:
                    return True
            time.sleep(0.1)
        return False
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def up_table(result: dict) -> dict:
    """`jam up`'s table of a run's result: jamming, counts and each agent's decisions, policy, latency."""
    keys = ("leader_jammed_pct", "follower_jammed_pct", "all_jammed_pct", "mean_episode_reward", "episodes",
            "steps", "missed_commands", "bag")
    out = {k: result[k] for k in keys if k in result}
    for a in result.get("agents", []):
        out[f"{a['agent']}.decisions"] = a["decisions"]
        out[f"{a['agent']}.policy"] = a["policy_version"]
        out[f"{a['agent']}.latency_p99_ms"] = a["latency_ms"]["p99"]
    return {k: (str(v) if isinstance(v, list) else v) for k, v in out.items()}


def run_up(cfg: ScenarioConfig, scenario: str, overrides: list[str], seed: int, episodes: int, policy: str,
           record: str, mode: str, rate: float, deterministic: bool, log_dir: Optional[str] = None,
           progress=None) -> dict:
    """Run the live system; returns the simulator's summary plus the agents' stats."""
    run_dir = Path(log_dir) if log_dir else Path(tempfile.mkdtemp(prefix="jam_up_"))
    run_dir.mkdir(parents=True, exist_ok=True)
    plan = system_plan(cfg, scenario, overrides, seed, episodes, policy, record and str(Path(record).resolve()),
                       mode, rate, deterministic, run_dir=str(run_dir))
    system = System(plan, run_dir / "logs")
    interrupted = {"sig": None}

    def on_signal(signum, frame):
        interrupted["sig"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    result: dict = {}
    try:
        system.start_before_simulator(cfg.num_jammers)
        sim = system.start(next(s for s in plan if s.executable == "simulator"))
        if progress:
            progress(f"started {len(system.procs)} processes; logs in {run_dir / 'logs'}")
        while sim.poll() is None:
            if interrupted["sig"] is not None:
                break
            dead = [k for k, p in system.procs.items() if p.poll() is not None and "simulator" not in k]
            if dead:
                raise RuntimeError(f"{', '.join(dead)} exited early; see {run_dir / 'logs'}")
            time.sleep(0.1)
    finally:
        system.stop_all()
        for s, h in old.items():
            signal.signal(s, h)
    summary_file = run_dir / "simulator.json"
    if summary_file.exists():
        result = json.loads(summary_file.read_text())
    result["agents"] = [json.loads(f.read_text()) for f in sorted(run_dir.glob("agent_*.json"))]
    result["interrupted"] = interrupted["sig"] is not None
    result["run_dir"] = str(run_dir)
    if record:
        result["bag"] = str(Path(record).resolve())
    result["exit_codes"] = {k: p.returncode for k, p in system.procs.items()}
    return result


