"""The agent node: one jammer's particle filters and frozen actor, in that jammer's namespace.

    ros2 run jam_agent agent --ros-args -r __ns:=/jammer_0 -p seed:=0 -p policy_path:=policy.safetensors

A lifecycle node (the standard lifecycle_msgs services ``get_state`` / ``change_state``):
configure loads and checks the configuration and the policy and compiles the filter kernels;
activate subscribes to the bearings; deactivate unsubscribes and waits until its last commands
and decisions are acknowledged (a signal shuts the context down first: a node stopped by Ctrl-C
cannot wait, so `jam up` deactivates its agents before stopping them); cleanup releases the policy;
shutdown does what deactivate and cleanup would, and the process then exits (status 0). With
``autostart`` (default true, as started by hand) it configures and activates itself, and exits
with status 2 if configuring fails; `jam up` sets it false and drives the transitions.

It subscribes only to its own namespace's `bearings` and publishes `beam_command` and `decision`
there; no topic connects two agents. Bad input (wrong sizes, non-finite angles, stale or
out-of-order steps) is logged, counted and dropped; it never stops the node.
Hot swap: set the parameter policy_path (what `ros2 param set` does) or call `reload`; the new
checkpoint is validated first, and takes effect atomically at the next step.
The decisions live in ``jam_agent.agent_core.AgentCore`` (ROS-free, unit-tested).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.task import Future

from jam_contract import codecs, records, topics
from jam_contract.executors import (freeze_startup_heap, init_node_process, make_executor, quiet_at_shutdown,
                                    raise_as_shutdown, spin)
from jam_contract.params import ParameterError, declare, refuse_unknown_parameters
from jam_interfaces import msg as jm
from jam_interfaces import srv as js
from jam_sim.config import ConfigError, load_scenario, parse_overrides

from .agent_core import ACTION_MODES, HOLD, AgentCore
from .checkpoint import CheckpointError

GRAPH_CHECK_S = 1.0  # how often the agent counts the publishers on its topics
ACK_TIMEOUT_S = 3.0  # deactivate waits at most this long for its last messages to be acknowledged
FINALIZE_S = 0.2  # after a shutdown transition: its change_state answer leaves before the process ends
SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


class AgentNode(LifecycleNode):
    def __init__(self, **kwargs):
        super().__init__("agent", **kwargs)
        self._guard_change_state()
        self.core = None
        self.failed = None  # why configure failed (autostart exits with it)
        self.finalized = Future()  # done once a shutdown transition has finalized the node: main stops spinning
        self._subscription = None
        self._mismatches_warned = 0
        self._staged_path = ""  # the file of the policy staged by jam swap
        self._recording_path = False  # set while a committed swap records its file in policy_path
        self._path_before_commit = None  # policy_path before the last commit: a cancel restores it
        try:
            self._declare_parameters()
            refuse_unknown_parameters(self)
        except ParameterError as err:
            self.failed = str(err)
            self.get_logger().fatal(self.failed)
            return
        self.add_on_set_parameters_callback(self._on_params)
        if self.autostart:
            try:
                if self.trigger_configure() == SUCCESS:
                    self.trigger_activate()
            except RuntimeError as err:  # a signal during configure: the transition's publish fails
                raise_as_shutdown(err, self.context.ok)  # ExternalShutdownException, as from a spin

    def _declare_parameters(self) -> None:
        d = self
        self.p_scenario = declare(d, "scenario", "paper_2v2", "scenario preset name or YAML file")
        self.p_overrides = list(declare(d, "overrides", [""], "dotted FIELD=VALUE overrides of the scenario"))
        declare(d, "policy_path", "", "policy file; set it to hot-swap (empty: the shipped default)",
                                read_only=False)
        self.p_mode = declare(d, "action_mode", "auto", "auto: the mode the policy file recommends",
                              choices=tuple(ACTION_MODES))
        self.p_deterministic = declare(d, "deterministic", False, "act with the policy mean (overrides action_mode)")
        self.p_particles = declare(d, "particles", 0, "particles per filter (0: the scenario's)", low=0)
        self.p_seed = declare(d, "seed", 0, "run seed: episode k uses seed + k", low=0)
        self.p_jammer = declare(d, "jammer", -1, "jammer index (-1: from the namespace /jammer_<w>)", low=-1)
        self.p_stats = declare(d, "stats_path", "", "write the agent's counters (JSON) here on exit")
        self.autostart = declare(d, "autostart", True, "configure and activate at start-up")


    # -- lifecycle ---------------------------------------------------------------------------------
    def _guard_change_state(self) -> None:
        """change_state answers success=false to a transition the current state does not offer
        (configure on an active agent, as a second `jam up` on the same domain sends). rclpy 7.1's
        own handler raises on a transition id that is not available, and a callback that raises ends
        the node's spin: one bad request would kill the agent."""
        service = self._service_change_state
        handle = service.callback

        def on_change_state(request, response):
            transition = request.transition
            offered = self._state_machine.available_transitions  # (id, label, start, ..., goal, ...)
            if not any((transition.label or transition.id) == (label if transition.label else tid)
                       for tid, label, *_ in offered):
                state = self._state_machine.current_state[1]
                self.get_logger().warn(f"change_state refused: transition {transition.label or transition.id} "
                                       f"is not available in state '{state}' (another jam up on this domain?)")
                response.success = False
                return response
            return handle(request, response)

        service.callback = on_change_state

    def on_configure(self, state) -> TransitionCallbackReturn:
        log = self.get_logger()
        try:
            self.core = self._make_core()
        except (ConfigError, CheckpointError, ParameterError) as err:
            self.failed = str(err)
            log.fatal(self.failed)
            return FAILURE
        core = self.core
        self.pub_cmd = self.create_lifecycle_publisher(jm.BeamCommand, topics.BEAM_COMMAND,
                                                       topics.qos(topics.BEAM_COMMAND))
        self.pub_dec = self.create_lifecycle_publisher(jm.DecisionRecord, topics.DECISION, topics.qos(topics.DECISION))
        self.reload_service = self.create_service(js.Reload, topics.RELOAD, self._on_reload)
        self._cmd_msg, self._dec_msg = jm.BeamCommand(), jm.DecisionRecord()  # refilled every step
        if self.get_namespace().rstrip("/") != topics.jammer_namespace(core.jammer):
            log.warn(f"namespace '{self.get_namespace()}' is not {topics.jammer_namespace(core.jammer)}: "
                     "topics are relative to the namespace")
        log.info(f"{core.name} configured: scenario '{core.cfg.name}', seed {core.seed}, "
                 f"{core.cfg.filter.num_particles} particles x {core.cfg.num_adversaries} adversaries, "
                 f"{'deterministic' if core.deterministic else 'stochastic'}, policy {core.version}")
        return SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        self._subscription = self.create_subscription(jm.Bearings, topics.BEARINGS, self._on_bearings,
                                                      topics.qos(topics.BEARINGS))
        self._graph_timer = self.create_timer(GRAPH_CHECK_S, self._count_foreign_publishers)
        return super().on_activate(state)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self.destroy_subscription(self._subscription)
        self.destroy_timer(self._graph_timer)
        self._subscription = None
        # the last commands and decisions must reach every reliable subscriber (the recorder) before
        # the node may go away: one budget for both, so that a dead reader costs it once
        deadline = time.monotonic() + ACK_TIMEOUT_S
        acked = all([pub.wait_for_all_acked(Duration(nanoseconds=int(max(0.0, deadline - time.monotonic()) * 1e9)))
                     for pub in (self.pub_dec, self.pub_cmd)])
        self.get_logger().info("deactivated: every command and decision acknowledged" if acked else
                               f"deactivated: not every command and decision acknowledged within {ACK_TIMEOUT_S:.0f} s")
        return super().on_deactivate(state)

    def _count_foreign_publishers(self) -> None:
        """Without DDS security anyone on the domain may publish on this jammer's topics: the
        simulator is the one publisher of its bearings, this agent the one of its commands. More
        (a second simulator, a player, another agent in this namespace, an intruder) are counted
        (the most seen at once) and named in a warning."""
        own = self.get_fully_qualified_name()
        bearings = self.get_publishers_info_by_topic(self.resolve_topic_name(topics.BEARINGS))
        commands = [i for i in self.get_publishers_info_by_topic(self.resolve_topic_name(topics.BEAM_COMMAND))
                    if f"{i.node_namespace.rstrip('/')}/{i.node_name}" != own]
        foreign = max(0, len(bearings) - 1) + len(commands)
        if foreign > self.core.counters["foreign_publishers"]:
            self.core.counters["foreign_publishers"] = foreign
            names = sorted({f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in bearings + commands})
            self.get_logger().warn(f"{foreign} publisher(s) more than expected on this jammer's bearings / "
                                   f"beam_command (nodes: {', '.join(names)}); counted: foreign_publishers")

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self.write_stats()
        for pub in (self.pub_cmd, self.pub_dec):
            self.destroy_lifecycle_publisher(pub)
        self.destroy_service(self.reload_service)
        self.core = None
        return SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        """From unconfigured, inactive or active: release what deactivate and cleanup would (the last
        commands acknowledged, the counters written), then end the process, as a finalized node has
        nothing left to do. It ends a moment later, so that the change_state answer goes out first."""
        if self._subscription is not None:
            self.on_deactivate(state)
        if self.core is not None:
            self.on_cleanup(state)
        self.get_logger().info("finalized: exiting")

        def finish() -> None:
            self.destroy_timer(self._finish_timer)
            if not self.finalized.done():
                self.finalized.set_result(0)

        self._finish_timer = self.create_timer(FINALIZE_S, finish)
        return SUCCESS

    def _make_core(self) -> AgentCore:
        jammer = self.p_jammer if self.p_jammer >= 0 else topics.jammer_index_from_namespace(self.get_namespace())
        if jammer is None:
            raise ConfigError(f"cannot tell the jammer from namespace '{self.get_namespace()}': start the agent in "
                              "/jammer_<w> or set the parameter 'jammer'")
        overrides = parse_overrides(self.p_overrides)
        if self.p_particles > 0:
            overrides["filter.num_particles"] = self.p_particles
        cfg = load_scenario(self.p_scenario, overrides, override_source="parameter 'overrides'")
        deterministic = True if self.p_deterministic else ACTION_MODES[self.p_mode]
        core = AgentCore(cfg, jammer, self.p_seed, deterministic)
        from .policies import default_policy_path, no_default_warning

        shipped = default_policy_path(cfg)
        policy = self.get_parameter("policy_path").value  # as set now: a swap since start-up, on a re-configure
        if policy:
            core.load(policy, immediate=True)
        elif shipped is not None:
            core.load(str(shipped), immediate=True)
            self.get_logger().info(f"no policy_path: using the shipped default policy {shipped.name}")
        else:
            self.get_logger().warn(no_default_warning(cfg))
        core.warm_up()  # with the policy it acts with (the untrained actor, made now, only without one)
        self._warn_training_mismatches(core)
        return core

    def _warn_training_mismatches(self, core: AgentCore) -> None:
        if core.training_mismatches:
            self.get_logger().warn("policy used outside its training scenario: " + "; ".join(core.training_mismatches))

    # -- data and swaps ------------------------------------------------------------------------------
    @quiet_at_shutdown
    def _on_bearings(self, msg) -> None:
        t0 = time.perf_counter_ns()
        core, log = self.core, self.get_logger()
        try:
            obs = codecs.msg_to_observation(msg, core.cfg.num_adversaries)
        except codecs.CodecError as err:
            core.reject("malformed bearings")
            log.warn(f"rejected bearings (episode {msg.episode} step {msg.step}): {err}", throttle_duration_sec=5.0)
            return
        out = core.decide(obs, now_s=time.monotonic())
        if out is None:
            log.warn(f"rejected bearings of run {obs.run_id:#x} episode {obs.episode} step {obs.step} "
                     f"({core.last_rejection})", throttle_duration_sec=5.0)
            return
        delta, beam, d = out
        if core.counters["noise_std_mismatch"] > self._mismatches_warned:
            self._mismatches_warned = core.counters["noise_std_mismatch"]
            log.warn(f"Bearings say p_m = {obs.noise_std:g}, this agent's filters assume "
                     f"{core.cfg.sensing.bearing_noise_std:g} (counted: noise_std_mismatch); start both "
                     "with the same scenario and overrides", throttle_duration_sec=10.0)
        self.pub_cmd.publish(codecs.command_to_msg(
            records.BeamCommand(obs.episode, obs.step, obs.stamp_ns, delta, beam, obs.run_id), core.jammer,
            self._cmd_msg))
        core.latencies_ns.append(time.perf_counter_ns() - t0)
        self.pub_dec.publish(codecs.decision_to_msg(records.DecisionRecord(
            obs.episode, obs.step, obs.stamp_ns, core.name, d.inputs[0, 0], delta, float(d.log_probs[0, 0]),
            core.version, obs.run_id), core.jammer, self._dec_msg))

    def _try_load(self, path: str, hold: bool = False) -> tuple[bool, str]:
        try:
            version = self.core.load(path, hold=hold)
        except CheckpointError as err:
            self.get_logger().error(f"policy refused, keeping {self.core.version}: {err}")
            return False, str(err)
        self.get_logger().info(f"policy {path} (version {version}) "
                               f"{'staged' if hold else 'takes over at the next step'}")
        self._warn_training_mismatches(self.core)
        return True, version

    def _on_params(self, params) -> SetParametersResult:
        for prm in params:
            # before configure just the value; a committed swap only records its path (_on_reload)
            if prm.name == "policy_path" and self.core is not None and not self._recording_path:
                path = prm.value
                if not path:  # as at start-up: the shipped default of the scenario
                    from .policies import default_policy_path

                    shipped = default_policy_path(self.core.cfg)
                    if shipped is None:
                        return SetParametersResult(successful=False, reason=(
                            f"policy_path '' means the shipped default, and scenario '{self.core.cfg.name}' has none"))
                    path = str(shipped)
                ok, why = self._try_load(path)
                if not ok:
                    return SetParametersResult(successful=False, reason=why)
        return SetParametersResult(successful=True)

    def _on_reload(self, request, response):
        """NEXT_STEP and STAGE load and validate; COMMIT names the step for the staged policy; CANCEL
        drops it. Every answer says where the agent is (jam swap picks the common step from it)."""
        core, R = self.core, js.Reload.Request
        if request.action in (R.NEXT_STEP, R.STAGE):
            ok, why = self._try_load(request.policy_path, hold=request.action == R.STAGE)
            response.success, response.policy_version = ok, why if ok else core.version
            response.message = ("staged" if request.action == R.STAGE else "validated; active from the next step") \
                if ok else why
            if ok and request.action == R.STAGE:
                self._staged_path = request.policy_path
            elif ok:  # it acts from the next step: the parameter says so (a re-configure loads it)
                self._record_policy_path(request.policy_path)
        elif request.action == R.COMMIT:
            held = core.pending_at
            why = core.commit(request.run_id, request.episode, request.step)
            response.success, response.message = why is None, why or codecs.takes_over_message(*core.last_commit)
            # the staged policy's version; once it has taken over (a resent commit), the running one's
            response.policy_version = core.pending[1] if why is None and core.pending else core.version
            if why is None and core.pending_at != held:  # not a resent commit, done already
                self.get_logger().info(f"staged policy {response.message}")
                self._path_before_commit = self.get_parameter("policy_path").value
                self._record_policy_path(self._staged_path)
        elif request.action == R.CANCEL:
            response.success = core.cancel()
            if response.success and self._path_before_commit is not None:  # a committed swap rolled back
                self._record_policy_path(self._path_before_commit)
            self._path_before_commit = None
            response.message = "cancelled" if response.success else "too late: the committed policy acts already"
            response.policy_version = core.version
        elif request.action == R.STATUS:
            pending = "none pending" if core.pending is None else "staged" if core.pending_at == HOLD else \
                f"committed for {core.pending_at[1]}/{core.pending_at[2]}"
            response.success, response.message, response.policy_version = True, pending, core.version
        else:
            response.success, response.message = False, f"unknown action {request.action}"
            response.policy_version = core.version
        response.run_id, response.episode, response.step = core.position()
        return response

    def _record_policy_path(self, path: str) -> None:
        """policy_path shows the policy that runs (or will, once committed), without loading it again:
        a re-configure loads what it says."""
        self._recording_path = True
        try:
            self.set_parameters([Parameter("policy_path", value=path)])
        finally:
            self._recording_path = False

    def write_stats(self) -> None:
        if self.core is None:
            return
        stats = self.core.stats()
        if self.p_stats:
            Path(self.p_stats).parent.mkdir(parents=True, exist_ok=True)
            Path(self.p_stats).write_text(json.dumps(stats))
        line = "stats: " + json.dumps(stats)
        if rclpy.ok():
            self.get_logger().info(line)
        else:  # stopped by a signal: rclpy's logging has shut down with the context
            print(f"[{self.core.name}] {line}", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    init_node_process(argv if argv is not None else sys.argv)
    try:
        node = AgentNode()
    except ExternalShutdownException:  # SIGINT / SIGTERM while it configured itself (autostart)
        rclpy.try_shutdown()
        return 0
    if node.failed is not None:  # autostart could not configure: the reason is logged
        node.destroy_node()
        rclpy.try_shutdown()
        return 2
    freeze_startup_heap()
    executor = make_executor()
    executor.add_node(node)
    try:
        spin(executor, until=node.finalized)
    except ExternalShutdownException:  # SIGINT / SIGTERM: rclpy's handlers shut the context down
        pass
    finally:  # also when spinning fails: the counters are what the run's summary reports, and the
        node.write_stats()  # node's endpoints leave the graph
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
