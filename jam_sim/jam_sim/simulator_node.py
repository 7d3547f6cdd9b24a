"""The simulator node: owns one world, publishes each jammer's observation in its namespace,
takes each jammer's beam command from there, and publishes ground truth under /world/.

    ros2 run jam_sim simulator --ros-args -p scenario:=paper_2v2 -p seed:=0 -p episodes:=10

Lockstep (default): publish step t; the command callback that completes step t steps the world and
publishes t + 1; a timer ends a step whose commands did not all come within ``command_timeout``
(the missing beam holds and the miss is counted). Realtime: a timer at ``rate`` steps the world
with each jammer's newest command; it never waits. Stepping never polls (only the start-up wait for
the participants checks the graph, every 50 ms).
Episode k of a run seeded S uses seed S + k for every random stream (world, sensing, and the
agents' filters and sampling), which is what makes a live run reproducible in-process.
The rules live in ``jam_sim.simulation.SimulatorCore`` (ROS-free, unit-tested); this node only
translates messages through the jam_contract codecs.
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool
from visualization_msgs.msg import MarkerArray

from jam_contract import codecs, records, topics
from jam_contract.executors import freeze_startup_heap, init_node_process, make_executor, quiet_at_shutdown, spin
from jam_contract.params import ParameterError, declare, refuse_unknown_parameters
from jam_interfaces import msg as jm

from .angles import wrap
from .config import ConfigError, load_scenario, parse_overrides
from .markers import WorldMarkers
from .simulation import SETTLE_TICK_S, SimulatorCore, settled

MODES = ("lockstep", "realtime")
WATCH_S = 0.5  # lockstep, until the first command is applied: how often the graph is checked for another simulator
ACK_TIMEOUT_S = 5.0  # the last messages may need a retransmission (the heartbeat period is 3 s); returns once acked


class SimulatorNode(Node):
    def __init__(self, **kwargs):
        super().__init__("simulator", **kwargs)
        self.finished = Future()  # done when the run ends; main spins until then
        self.error = None
        self.summary_written = False
        try:
            self._declare_parameters()
            refuse_unknown_parameters(self)
            self.cfg = load_scenario(self.scenario, parse_overrides(self.overrides), override_source="parameter 'overrides'")
        except (ConfigError, ParameterError) as err:
            self.error = str(err)
            self.get_logger().fatal(self.error)
            self.finished.set_result(2)
            return
        cfg = self.cfg
        self.core = SimulatorCore(cfg, self.seed, int(round(1e9 / self.rate)), self.run_id)
        run = self.core.run_id
        self.markers = WorldMarkers(cfg, self.core.world)
        self.episode = self.first_episode
        self.aborted = False
        self.t_run = time.monotonic()
        self.t_end = None
        self._make_endpoints()
        self._step_timer = None
        self.paused = False
        self._deferred_step = None  # the step whose observations wait for the end of a pause
        self.create_service(SetBool, "~/pause", self._on_pause)
        if self.wait_agents < 0:  # default: lockstep (or recording) waits; plain realtime starts at once
            self.wait_agents = 30.0 if (self.mode == "lockstep" or self.wait_recorder) else 0.0
        self.get_logger().info(
            f"scenario '{cfg.name}' ({cfg.num_jammers} jammers, {cfg.num_adversaries} adversaries), {self.mode}, "
            f"seed {self.seed}, episodes {self.episodes if self.episodes > 0 else 'unlimited'}, run id {run:#x}")
        if self.wait_agents > 0:  # the wait is before the first tick: realtime stepping still never blocks
            self._wait_deadline = time.monotonic() + self.wait_agents
            self._wait_timer = self.create_timer(0.05, self._check_participants)
        else:
            self._start_run()

    # -- set-up ------------------------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        d = self
        self.scenario = declare(d, "scenario", "paper_2v2", "scenario preset name or YAML file")
        self.overrides = list(declare(d, "overrides", [""], "dotted FIELD=VALUE overrides of the scenario"))
        self.seed = declare(d, "seed", 0, "run seed: episode k uses seed + k", low=0)
        self.episodes = declare(d, "episodes", 1, "episodes to run (<= 0: until stopped)")
        self.first_episode = declare(d, "first_episode", 0, "number of the first episode", low=0)
        self.mode = declare(d, "mode", "lockstep", "lockstep or realtime", choices=MODES)
        self.rate = declare(d, "rate", 10.0, "steps per second (realtime) and stamp spacing", low=1e-6)
        self.timeout = declare(d, "command_timeout", 1.0, "lockstep: seconds to wait for every command", low=1e-6)
        self.marker_every = declare(d, "marker_every", 10, "publish markers every N steps (0: never)", low=0)
        self.wait_agents = declare(d, "wait_for_agents", -1.0, "seconds to wait for the agents before the first "
                                   "step (< 0: 30 in lockstep or when recording, else 0)")
        self.wait_recorder = declare(d, "wait_for_recorder", False, "also wait for a recorder on every topic")
        self.summary_path = declare(d, "summary_path", "", "write the run summary (JSON) here")
        self.run_id = declare(d, "run_id", 0, "this run's id in every message (0: a random one)", low=0,
                              high=2**63 - 1)

    def _make_endpoints(self) -> None:
        W = self.cfg.num_jammers
        self.pub_bearings = [self.create_publisher(jm.Bearings, topics.jammer_topic(w, topics.BEARINGS),
                                                   topics.qos(topics.BEARINGS)) for w in range(W)]
        self.pub_beam = [self.create_publisher(jm.BeamState, topics.jammer_topic(w, topics.BEAM_STATE),
                                               topics.qos(topics.BEAM_STATE)) for w in range(W)]
        self.pub_clock = self.create_publisher(Clock, topics.CLOCK, topics.qos(topics.CLOCK))
        self.pub_truth = self.create_publisher(jm.GroundTruth, topics.GROUND_TRUTH, topics.qos(topics.GROUND_TRUTH))
        self.pub_status = self.create_publisher(jm.JamStatus, topics.JAM_STATUS, topics.qos(topics.JAM_STATUS))
        self.pub_episode = self.create_publisher(jm.EpisodeEvent, topics.EPISODE, topics.qos(topics.EPISODE))
        self.pub_markers = self.create_publisher(MarkerArray, topics.MARKERS, topics.qos(topics.MARKERS))
        # one message per publisher, refilled every step (the codecs' ``out``)
        self._bearings_msgs = [jm.Bearings() for _ in range(W)]
        self._beam_msgs = [jm.BeamState() for _ in range(W)]
        self._status_msg, self._truth_msg = jm.JamStatus(), jm.GroundTruth()
        self.sub_commands = [self.create_subscription(
            jm.BeamCommand, topics.jammer_topic(w, topics.BEAM_COMMAND),
            lambda msg, w=w: self._on_command(w, msg), topics.qos(topics.BEAM_COMMAND)) for w in range(W)]

    def _participants_matched(self) -> bool:
        listeners = 2 if self.wait_recorder else 1  # the agent (+ the recorder) on each jammer's bearings
        ok = all(p.get_subscription_count() >= listeners for p in self.pub_bearings)
        # matched, not merely discovered: a command sent before the match would be lost
        ok = ok and all(s.get_publisher_count() > 0 for s in self.sub_commands)
        if self.wait_recorder:
            world = [self.pub_clock, self.pub_truth, self.pub_status, self.pub_episode, self.pub_markers]
            ok = ok and all(p.get_subscription_count() > 0 for p in world + self.pub_beam)
        return ok

    def _refuse_if_another_simulator(self, *timers) -> bool:
        """A second simulator on the domain would mix its episodes into the agents and the bag of the
        first: the newcomer (still waiting for its participants, or running with every command
        refused) refuses, naming the other; ``timers`` end with it."""
        infos = self.get_publishers_info_by_topic(topics.EPISODE)
        if len(infos) <= 1:  # our own publisher only
            return False
        names = sorted({f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos})
        self.error = (f"another publisher of {topics.EPISODE} is on this domain ({len(infos)} with ours; nodes: "
                      f"{', '.join(names)}): another simulator, or a player replaying a bag. Refusing to start; "
                      "stop it or use another ROS_DOMAIN_ID")
        self.get_logger().fatal(self.error)
        for timer in timers:
            self.destroy_timer(timer)
        self.finished.set_result(2)
        return True

    @quiet_at_shutdown
    def _check_participants(self) -> None:
        if self._refuse_if_another_simulator(self._wait_timer):
            return
        matched = self._participants_matched()
        if not matched and time.monotonic() < self._wait_deadline:
            return
        self.destroy_timer(self._wait_timer)
        if not matched:
            self.get_logger().warn(f"not every agent/listener appeared within {self.wait_agents:.0f} s; "
                                   "starting anyway")
            self._start_run()
        else:
            self._settle_from, self._nodes_seen = time.monotonic(), set(self.get_node_names_and_namespaces())
            self._wait_timer = self.create_timer(SETTLE_TICK_S, self._settled)

    @quiet_at_shutdown
    def _settled(self) -> None:
        if self._refuse_if_another_simulator(self._wait_timer):
            return
        nodes = set(self.get_node_names_and_namespaces())
        changed, self._nodes_seen = bool(nodes - self._nodes_seen), nodes  # new ones (one leaving is no discovery)
        if not settled(time.monotonic() - self._settle_from, changed):
            return
        self.destroy_timer(self._wait_timer)
        self._start_run()

    # -- the run -----------------------------------------------------------------------------------
    def _start_run(self) -> None:
        self.t_run = time.monotonic()
        if self.mode == "lockstep":
            self._step_timer = self.create_timer(self.timeout, self._complete_step)
            if self.wait_agents > 0:  # discovery can miss a busy simulator for seconds: checked on
                self._watch_timer = self.create_timer(WATCH_S, self._watch_for_another_simulator)
        else:
            self._step_timer = self.create_timer(1.0 / self.rate, self._complete_step)
        self._start_episode()

    @quiet_at_shutdown
    def _watch_for_another_simulator(self) -> None:
        """Until the first command is applied: the agents of a system already running refuse a second
        run's Bearings (AgentCore: another run while one is under way), so a newcomer that missed
        the other simulator at start-up has every command refused; it refuses once it sees it."""
        if self.core.commands_applied > 0 or self.finished.done():
            self.destroy_timer(self._watch_timer)
            return
        self._refuse_if_another_simulator(self._watch_timer, self._step_timer)

    def _more_episodes(self) -> bool:
        return self.episodes <= 0 or self.episode < self.first_episode + self.episodes

    def _start_episode(self) -> None:
        self.episode_seed = self.core.start_episode(self.episode)
        self._publish_clock()
        self._publish_event(records.EPISODE_START, 0)
        self._publish_step(0)

    @quiet_at_shutdown
    def _on_pause(self, request, response):
        """~/pause (std_srvs/SetBool): true holds the run before the next step's observations go out
        (jam up does so while it restarts a dead recorder, so that nothing runs unrecorded); false
        goes on from there."""
        self.paused = bool(request.data)
        if not self.paused and self._deferred_step is not None:
            t, self._deferred_step = self._deferred_step, None
            self._publish_step(t)
            if self.mode == "realtime":
                self._step_timer.reset()
        response.success, response.message = True, "paused" if self.paused else "running"
        return response

    def _publish_step(self, t: int) -> None:
        """Step t's observations first (the agents start deciding at once), then what only the
        recorder and visualisation read: /clock and the beam states. Paused: held until resumed."""
        if self.paused:
            self._deferred_step = t
            self._step_timer.cancel()  # no timeout (lockstep) and no tick (realtime) while paused
            return
        core, cfg = self.core, self.cfg
        core.begin_step(t)
        stamp = core.stamp_ns()
        beams = core.world.beams[0]
        for w in range(cfg.num_jammers):
            obs = records.Observation(core.episode, t, stamp, float(beams[w]), core.bearings[0, w],
                                      cfg.sensing.bearing_noise_std, core.run_id)
            self.pub_bearings[w].publish(codecs.observation_to_msg(obs, w, self._bearings_msgs[w]))
        if self.mode == "lockstep":
            self._step_timer.reset()  # the timeout counts from this step's observations
        self._publish_clock()
        world_angles = core.world.geometry.beam_world_angle(beams)
        for w in range(cfg.num_jammers):
            self.pub_beam[w].publish(codecs.beam_state_to_msg(records.BeamState(
                core.episode, t, stamp, float(beams[w]), float(wrap(world_angles[w])),
                math.radians(cfg.beam.beamwidth_deg), int(core.missed[w]), core.run_id), w, self._beam_msgs[w]))

    @quiet_at_shutdown
    def _on_command(self, jammer: int, msg) -> None:
        if self.finished.done():
            return
        self.core.offer_command(jammer, codecs.msg_to_command(msg), self.mode)
        if self.mode == "lockstep" and self.core.step_complete():
            self._complete_step()

    @quiet_at_shutdown
    def _complete_step(self) -> None:
        """Lockstep: the last command came, or the timeout; realtime: the tick. The next step's
        observations go out before this step's outcome: the agents decide while it is published."""
        if self.finished.done():
            return
        core, cfg = self.core, self.cfg
        t = core.step
        res = core.advance(core.take_deltas(self.mode))
        stamp = core.stamp_ns()
        status = records.JamStatus(core.episode, t, stamp, res.jammed_any[0], res.jammed[0].sum(axis=0),
                                   res.rewards[0], res.beams[0].copy(), core.run_id)
        truth = records.GroundTruth(core.episode, t, stamp, core.world.pos[0].copy(), core.world.heading[0].copy(),
                                    core.run_id)
        markers = self.markers.update(stamp) if self.marker_every > 0 and t % self.marker_every == 0 else None
        core.global_step += 1
        more = t + 1 < cfg.world.episode_steps
        if more:
            self._publish_step(t + 1)
        self.pub_status.publish(codecs.jam_status_to_msg(status, self._status_msg))
        self.pub_truth.publish(codecs.ground_truth_to_msg(truth, self._truth_msg))
        if markers is not None:
            self.pub_markers.publish(markers)
        if not more:
            self._end_episode()

    def _end_episode(self) -> None:
        core = self.core
        core.end_episode()
        self._publish_clock()
        self._publish_event(records.EPISODE_END, self.cfg.world.episode_steps)
        s = core.metrics.summary()
        self.get_logger().info(
            f"episode {self.episode} done: leader {s['leader_jammed_pct']:.1f} % follower "
            f"{s['follower_jammed_pct']:.1f} % all {s['all_jammed_pct']:.1f} % (cumulative), "
            f"missed commands {core.missed.tolist()}")
        self.episode += 1
        if self._more_episodes():
            self._start_episode()
        else:
            self._finish()

    def _finish(self) -> None:
        self.t_end = time.monotonic()  # stepping is over: the handshake below is not part of steps_per_s
        self.destroy_timer(self._step_timer)
        # the last messages must reach every reliable subscriber before the publishers go away
        # one budget for all: a reader that died (a killed recorder) must not cost a second per topic
        deadline = time.monotonic() + ACK_TIMEOUT_S
        for p in [self.pub_episode, self.pub_status, self.pub_truth, self.pub_clock] + self.pub_bearings:
            p.wait_for_all_acked(Duration(nanoseconds=int(max(0.0, deadline - time.monotonic()) * 1e9)))
        self.write_summary()
        self.finished.set_result(0)

    def _publish_clock(self) -> None:
        self.pub_clock.publish(Clock(clock=codecs.ns_to_stamp(self.core.stamp_ns())))

    def _publish_event(self, event: int, steps: int) -> None:
        self.pub_episode.publish(codecs.episode_event_to_msg(records.EpisodeEvent(
            self.core.episode, event, steps, self.episode_seed, self.cfg.name, self.core.stamp_ns(),
            run_id=self.core.run_id)))

    def summary(self) -> dict:
        wall = (self.t_end or time.monotonic()) - self.t_run
        return self.core.summary() | {
            "wall_s": wall, "steps_per_s": self.core.metrics.steps / wall if wall > 0 else None,
            "aborted": self.aborted, "episodes_completed": self.episode - self.first_episode, "mode": self.mode,
            "first_episode": self.first_episode,
            # on time.monotonic(), which every process of the machine shares (jam bench ros's CPU figures)
            "stepping_monotonic_s": [self.t_run, self.t_end or time.monotonic()]}

    def write_summary(self) -> dict:
        summary = self.summary()
        if self.summary_path:
            Path(self.summary_path).parent.mkdir(parents=True, exist_ok=True)
            Path(self.summary_path).write_text(json.dumps(records.json_safe(summary), default=float))
        self.summary_written = True  # only once written: a write cut short is done again on the way out
        line = "summary: " + json.dumps(records.json_safe(summary), default=float)
        if rclpy.ok():
            self.get_logger().info(line)
        else:  # stopped by a signal: rclpy's logging has shut down with the context
            print(f"[simulator] {line}", file=sys.stderr, flush=True)
        return summary


def main(argv=None) -> int:
    init_node_process(argv if argv is not None else sys.argv)
    node = SimulatorNode()
    freeze_startup_heap()
    executor = make_executor()
    executor.add_node(node)
    rc = 0
    try:
        spin(executor, until=node.finished)
        rc = node.finished.result()
    except ExternalShutdownException:  # SIGINT / SIGTERM: rclpy's handlers shut the context down
        # the context is shut down already: the episode under way ends without an END event, which
        # is what marks it incomplete for the dataset
        pass
    finally:  # also when spinning fails: what was done is reported, and the node's endpoints leave
        if node.error is None and not node.summary_written:
            node.aborted = True
            node.write_summary()
        node.destroy_node()
        rclpy.try_shutdown()
    return rc


if __name__ == "__main__":
    sys.exit(main())
