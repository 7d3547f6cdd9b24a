"""The agent node: one jammer's particle filters and frozen actor, in that jammer's namespace.

    ros2 run jam_agent agent --ros-args -r __ns:=/jammer_0 -p seed:=0 -p policy_path:=policy.safetensors

It subscribes only to its own namespace's `bearings` and publishes `beam_command` and `decision`
there; no topic connects two agents. Bad input (wrong sizes, non-finite angles, stale or
out-of-order steps) is logged, counted and dropped; it never stops the node.
Hot swap: set the parameter policy_path (what `ros2 param set` does) or call `reload`; the new
checkpoint is validated first, and takes effect atomically at the next step.
"""
from __future__ import annotations

import json
import signal
import sys
import time
from typing import Optional
from pathlib import Path

import numpy as np

from jam_sim.config import ConfigError, ScenarioConfig, load_scenario, parse_overrides

from .actor import apply_action
from .checkpoint import CheckpointError, load_policy, untrained_version
from .team import JammerTeam, make_actor


class AgentCore:
    """The ROS-free part: episode tracking, input checks, decisions, counters, policy swaps."""

    def __init__(self, cfg: ScenarioConfig, jammer: int, seed: int, deterministic: Optional[bool] = None,
                 policy_seed: int = 0):
        """``deterministic`` None: act in the mode the policy file recommends (its ``acting_mode``:
        the mode it jams best in; stochastic for files without one)."""
        if not 0 <= jammer < cfg.num_jammers:
            raise ConfigError(f"jammer index {jammer} outside the scenario's {cfg.num_jammers} jammers")
        self.cfg = cfg
        self.jammer = int(jammer)
        self.name = f"jammer_{jammer}"
        self.seed = int(seed)
        self.actor = make_actor(cfg, policy_seed)
        self.version = untrained_version(policy_seed)
        self.fixed_mode = deterministic
        self.team = JammerTeam(cfg, self.actor, 1, jammer_ids=[jammer], deterministic=bool(deterministic))
        self.pending = None  # (actor, version, acting mode) to take over at the next step
        self.episode = None
        self.last_step = -1
        self.counters = {"received": 0, "decisions": 0, "missing_bearings": 0, "swaps": 0}
        self.rejected: dict[str, int] = {}
        self.latencies_ns: list[int] = []

    def load(self, path: str, immediate: bool = False) -> str:
        """Validate a checkpoint; it becomes active at the next step (or now). Raises CheckpointError."""
        ckpt = load_policy(path, self.cfg)
        if immediate:
            self._activate(ckpt.actor, ckpt.version, ckpt.acting_mode)
        else:
            self.pending = (ckpt.actor, ckpt.version, ckpt.acting_mode)
        return ckpt.version

    @property
    def deterministic(self) -> bool:
        return self.team.deterministic

    def _activate(self, actor, version: str, acting_mode: str = "stochastic") -> None:
        self.actor, self.version = actor, version
        self.team.deterministic = acting_mode == "deterministic" if self.fixed_mode is None else self.fixed_mode
        self.team.set_actor(actor)

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def decide(self, obs):
        """An Observation -> (delta, new beam angle, Decision) or None when the input is rejected."""
        self.counters["received"] += 1
        if self.episode is not None and obs.episode < self.episode:
            self.reject("stale episode")
            return None
        if obs.episode == self.episode and obs.step <= self.last_step:
            self.reject("stale or out-of-order step")
            return None
        if obs.episode != self.episode:
            if obs.step != 0:
                # joined mid-episode: act anyway, but the streams cannot match a full run
                self.reject("episode joined mid-way")
            self.episode = obs.episode
            self.team.reset([self.seed + obs.episode])
        elif obs.step != self.last_step + 1:
            self.reject("skipped steps")
        if self.pending is not None:  # the swap happens here, between two steps
            self._activate(*self.pending)
            self.pending = None
            self.counters["swaps"] += 1
        self.last_step = obs.step
        if np.isnan(obs.bearings).any():
            self.counters["missing_bearings"] += int(np.isnan(obs.bearings).sum())
        d = self.team.decide(obs.bearings.reshape(1, 1, -1), np.array([[obs.beam_angle]]))
        self.counters["decisions"] += 1
        delta = float(d.actions[0, 0])
        beam = float(apply_action(obs.beam_angle, delta, self.cfg.beam.max_slew))  # what the simulator will do
        return delta, beam, d

    def warm_up(self) -> None:
        """Compile the numba kernels before the first real bearings arrive (a fresh cache takes
        seconds, longer than a lockstep command timeout); leaves no trace in the streams."""
        scratch = JammerTeam(self.cfg, self.actor, 1, jammer_ids=[self.jammer])
        scratch.reset([0])
        scratch.decide(np.zeros((1, 1, self.cfg.num_adversaries)), np.zeros((1, 1)))

    def stats(self) -> dict:
        lat = np.array(self.latencies_ns, dtype=np.float64) / 1e6
        return {"agent": self.name, "policy_version": self.version, **self.counters, "rejected": dict(self.rejected),
                "latency_ms": {"p50": float(np.percentile(lat, 50)) if lat.size else None,
                               "p99": float(np.percentile(lat, 99)) if lat.size else None,
                               "max": float(lat.max()) if lat.size else None, "n": int(lat.size)}}


def main(argv=None) -> int:
    import rclpy
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node

    from jam_contract import codecs, records, topics
    from jam_contract.executors import make_executor
    from jam_interfaces import msg as jm
    from jam_interfaces import srv as js


    rclpy.init(args=argv if argv is not None else sys.argv)
    node = Node("agent")
    log = node.get_logger()
    p = node.declare_parameter
    scenario = p("scenario", "paper_2v2").value
    overrides = list(p("overrides", [""]).value)
    policy_path = p("policy_path", "").value
    # action_mode auto: the mode the policy file recommends; `deterministic: true` forces the mean
    action_mode = p("action_mode", "auto").value
    deterministic = {"auto": None, "stochastic": False, "deterministic": True}.get(action_mode, "bad")
    if bool(p("deterministic", False).value):
        deterministic = True
    particles = int(p("particles", 0).value)
    seed = int(p("seed", 0).value)
    jammer = int(p("jammer", -1).value)
    stats_path = p("stats_path", "").value
    if jammer < 0:
        jammer = topics.jammer_index_from_namespace(node.get_namespace())
    try:
        if seed < 0:
            raise ConfigError(f"parameter 'seed' must be >= 0, got {seed}")
        if deterministic == "bad":
            raise ConfigError(f"parameter 'action_mode' must be auto, stochastic or deterministic, got {action_mode!r}")
        if jammer is None:
            raise ConfigError(f"cannot tell the jammer from namespace '{node.get_namespace()}': start the agent in "
                              "/jammer_<w> or set the parameter 'jammer'")
        ov = parse_overrides(overrides)
        if particles > 0:
            ov["filter.num_particles"] = particles
        cfg = load_scenario(scenario, ov)
        core = AgentCore(cfg, jammer, seed, deterministic)
        core.warm_up()
        from .policies import default_policy_path

        shipped = default_policy_path()
        if policy_path:
            core.load(policy_path, immediate=True)
            log.info(f"policy {policy_path} (version {core.version})")
        elif shipped is not None:
            core.load(str(shipped), immediate=True)
            log.info(f"no policy_path: using the shipped default policy {shipped.name} (version {core.version})")
        else:
            log.warn(f"no policy_path and no shipped default policy: using an untrained seeded actor ({core.version})")
    except (ConfigError, CheckpointError) as err:
        log.fatal(str(err))
        node.destroy_node()
        rclpy.try_shutdown()
        return 2
    if node.get_namespace().rstrip("/") != topics.jammer_namespace(jammer):
        log.warn(f"namespace '{node.get_namespace()}' is not {topics.jammer_namespace(jammer)}: "
                 "topics are relative to the namespace")
    M = cfg.num_adversaries
    pub_cmd = node.create_publisher(jm.BeamCommand, topics.BEAM_COMMAND, topics.qos(topics.BEAM_COMMAND))
    pub_dec = node.create_publisher(jm.DecisionRecord, topics.DECISION, topics.qos(topics.DECISION))

    def on_bearings(msg):
        t0 = time.perf_counter_ns()
        try:
            obs = codecs.msg_to_observation(msg, M)
        except codecs.CodecError as err:
            core.reject("malformed bearings")
            log.warn(f"rejected bearings (episode {msg.episode} step {msg.step}): {err}", throttle_duration_sec=5.0)
            return
        out = core.decide(obs)
        if out is None:
            log.warn(f"rejected bearings episode {obs.episode} step {obs.step} (stale or out of order)",
                     throttle_duration_sec=5.0)
            return
        delta, beam, d = out
        pub_cmd.publish(codecs.command_to_msg(records.BeamCommand(obs.episode, obs.step, obs.stamp_ns, delta, beam),
                                              jammer))
        core.latencies_ns.append(time.perf_counter_ns() - t0)
        pub_dec.publish(codecs.decision_to_msg(records.DecisionRecord(
            obs.episode, obs.step, obs.stamp_ns, core.name, d.inputs[0, 0], delta, float(d.log_probs[0, 0]),
            core.version), jammer))

    node.create_subscription(jm.Bearings, topics.BEARINGS, on_bearings, topics.qos(topics.BEARINGS))

    def try_load(path: str) -> tuple[bool, str]:
        try:
            version = core.load(path)
        except CheckpointError as err:
            log.error(f"policy refused, keeping {core.version}: {err}")
            return False, str(err)
        log.info(f"policy {path} (version {version}) takes over at the next step")
        return True, version

    def on_params(params):
        for prm in params:
            if prm.name == "policy_path":
                if not prm.value:
                    return SetParametersResult(successful=False, reason="policy_path must not be empty")
                ok, why = try_load(prm.value)
                if not ok:
                    return SetParametersResult(successful=False, reason=why)
            elif prm.name in ("scenario", "overrides", "particles", "seed", "jammer", "deterministic", "action_mode"):
                return SetParametersResult(successful=False, reason=f"'{prm.name}' is fixed at start-up")
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_params)

    def on_reload(request, response):
        ok, why = try_load(request.policy_path)
        response.success = ok
        response.message = "validated; active from the next step" if ok else why
        response.policy_version = why if ok else core.version
        return response

    node.create_service(js.Reload, topics.RELOAD, on_reload)

    executor = make_executor()
    executor.add_node(node)
    stop = {"flag": False}

    def request_stop(signum, frame):
        stop["flag"] = True

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    log.info(f"{core.name} ready: scenario '{cfg.name}', seed {seed}, "
             f"{cfg.filter.num_particles} particles x {M} adversaries, "
             f"{'deterministic' if core.deterministic else 'stochastic'}")
    try:
        while not stop["flag"] and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    stats = core.stats()
    log.info("stats: " + json.dumps(stats))
    if stats_path:
        Path(stats_path).parent.mkdir(parents=True, exist_ok=True)
        Path(stats_path).write_text(json.dumps(stats))
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
