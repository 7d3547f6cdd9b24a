"""The simulator node: owns one world, publishes each jammer's observation in its namespace,
takes each jammer's beam command from there, and publishes ground truth under /world/.

    ros2 run jam_sim simulator --ros-args -p scenario:=paper_2v2 -p seed:=0 -p episodes:=10

Lockstep (default): publish step t, wait for every agent's command for t (or the timeout, after
which the missing beam holds and the miss is counted), then step. Realtime: a fixed rate that
never blocks; each jammer's newest command is applied at the next tick.
Episode k of a run seeded S uses seed S + k for every random stream (world, sensing, and the
agents' filters and sampling), which is what makes a live run reproducible in-process.
"""
from __future__ import annotations

import json
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np

from .angles import wrap
from .config import ConfigError, ScenarioConfig, load_scenario, parse_overrides
from .metrics import JamMetrics
from .world import BatchedWorld


class SimulatorCore:
    """The ROS-free part of the node: world, episode bookkeeping, command matching, metrics."""

    def __init__(self, cfg: ScenarioConfig, seed: int, dt_ns: int):
        self.cfg = cfg
        self.seed = int(seed)
        self.dt_ns = int(dt_ns)
        self.world = BatchedWorld(cfg, 1)
        self.metrics = JamMetrics(cfg.num_adversaries)
        self.episode = -1
        self.step = 0
        self.global_step = 0
        self.bearings = None
        self.episode_reward = 0.0
        self.missed = np.zeros(cfg.num_jammers, dtype=np.int64)
        self.rejected: dict[str, int] = {}

    def stamp_ns(self) -> int:
        return self.global_step * self.dt_ns

    def start_episode(self, episode: int) -> int:
        self.episode = int(episode)
        self.step = 0
        self.episode_reward = 0.0
        seed = self.seed + self.episode
        self.bearings = self.world.reset([seed])
        return seed

    def reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def advance(self, deltas: np.ndarray):
        res = self.world.step(np.asarray(deltas, dtype=np.float64).reshape(1, -1))
        self.metrics.add_step(res.jammed_any, res.rewards)
        self.episode_reward += float(res.rewards.sum())
        self.bearings = res.bearings
        return res

    def end_episode(self) -> None:
        self.metrics.end_episodes([self.episode_reward])

    def summary(self) -> dict:
        return {**self.metrics.summary(), "missed_commands": [int(m) for m in self.missed],
                "rejected_commands": dict(self.rejected), "scenario": self.cfg.name, "seed": self.seed}


def main(argv=None) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock

    from jam_contract import codecs, records, topics
    from jam_contract.executors import make_executor
    from jam_interfaces import msg as jm

    from .markers import world_markers

    rclpy.init(args=argv if argv is not None else sys.argv)
    node = Node("simulator")
    log = node.get_logger()
    p = node.declare_parameter
    scenario = p("scenario", "paper_2v2").value
    overrides = p("overrides", [""]).value
    seed = int(p("seed", 0).value)
    episodes = int(p("episodes", 1).value)
    first_episode = int(p("first_episode", 0).value)
    mode = p("mode", "lockstep").value
    rate = float(p("rate", 10.0).value)
    timeout = float(p("command_timeout", 1.0).value)
    marker_every = int(p("marker_every", 10).value)
    wait_agents = float(p("wait_for_agents", -1.0).value)
    wait_recorder = bool(p("wait_for_recorder", False).value)
    summary_path = p("summary_path", "").value
    try:
        if mode not in ("lockstep", "realtime"):
            raise ConfigError(f"parameter 'mode' must be lockstep or realtime, got '{mode}'")
        if rate <= 0 or timeout <= 0:
            raise ConfigError("parameters 'rate' and 'command_timeout' must be > 0")
        if seed < 0 or first_episode < 0:
            raise ConfigError("parameters 'seed' and 'first_episode' must be >= 0")
        cfg = load_scenario(scenario, parse_overrides(overrides))
    except ConfigError as err:
        log.fatal(str(err))
        node.destroy_node()
        rclpy.try_shutdown()
        return 2
    W, M = cfg.num_jammers, cfg.num_adversaries
    core = SimulatorCore(cfg, seed, int(round(1e9 / rate)))

    pub_bearings = [node.create_publisher(jm.Bearings, topics.jammer_topic(w, topics.BEARINGS),
                                          topics.qos(topics.BEARINGS)) for w in range(W)]
    pub_beam = [node.create_publisher(jm.BeamState, topics.jammer_topic(w, topics.BEAM_STATE),
                                      topics.qos(topics.BEAM_STATE)) for w in range(W)]
    pub_clock = node.create_publisher(Clock, topics.CLOCK, topics.qos(topics.CLOCK))
    pub_truth = node.create_publisher(jm.GroundTruth, topics.GROUND_TRUTH, topics.qos(topics.GROUND_TRUTH))
    pub_status = node.create_publisher(jm.JamStatus, topics.JAM_STATUS, topics.qos(topics.JAM_STATUS))
    pub_episode = node.create_publisher(jm.EpisodeEvent, topics.EPISODE, topics.qos(topics.EPISODE))
    from visualization_msgs.msg import MarkerArray
    pub_markers = node.create_publisher(MarkerArray, topics.MARKERS, topics.qos(topics.MARKERS))

    commands: list[dict[int, records.BeamCommand]] = [dict() for _ in range(W)]

    def on_command(w: int):
        def cb(msg):
            c = codecs.msg_to_command(msg)
            # lockstep: a command for a step already taken is stale; realtime: the newest counts
            if c.episode != core.episode or (mode == "lockstep" and c.step < core.step):
                core.reject("stale")
                return
            if not math.isfinite(c.delta):
                # counted, and the beam holds at once: waiting for the timeout would stall lockstep
                core.reject("non-finite delta")
                c = records.BeamCommand(c.episode, c.step, c.stamp_ns, 0.0, math.nan)
            commands[w][c.step] = c
        return cb

    sub_commands = [node.create_subscription(jm.BeamCommand, topics.jammer_topic(w, topics.BEAM_COMMAND),
                                             on_command(w), topics.qos(topics.BEAM_COMMAND)) for w in range(W)]

    executor = make_executor()
    executor.add_node(node)
    stopping = {"flag": False}

    def request_stop(signum, frame):
        stopping["flag"] = True

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)

    def spin_until(cond, deadline: float) -> bool:
        while not cond():
            if stopping["flag"]:
                return False
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return cond()
            executor.spin_once(timeout_sec=min(remaining, 0.05))
        return True

    # wait until the agents (and, if asked, a recorder) are matched with our publishers
    world_pubs = [pub_clock, pub_truth, pub_status, pub_episode, pub_markers] + pub_beam

    def matched():
        listeners = 2 if wait_recorder else 1  # the agent (+ the recorder) on each jammer's bearings
        ok = all(pb.get_subscription_count() >= listeners for pb in pub_bearings)
        # matched, not merely discovered: a command sent before the match would be lost
        ok = ok and all(sc.get_publisher_count() > 0 for sc in sub_commands)
        if wait_recorder:
            ok = ok and all(pb.get_subscription_count() > 0 for pb in world_pubs)
        return ok

    if wait_agents < 0:  # default: lockstep (or recording) waits; plain realtime starts at once
        wait_agents = 30.0 if (mode == "lockstep" or wait_recorder) else 0.0
    if wait_agents > 0:  # the wait is before the first tick: realtime stepping still never blocks
        if not spin_until(matched, time.monotonic() + wait_agents):
            if not stopping["flag"]:
                log.warn(f"not every agent/listener appeared within {wait_agents:.0f} s; starting anyway")
        else:
            # discovery of the reverse direction (agent's subscription to us) settles a moment later
            spin_until(lambda: False, time.monotonic() + 0.3)

    def publish_clock():
        clk = Clock()
        clk.clock = codecs.ns_to_stamp(core.stamp_ns())
        pub_clock.publish(clk)

    def publish_observations():
        stamp = core.stamp_ns()
        beams = core.world.beams[0]
        for w in range(W):
            obs = records.Observation(core.episode, core.step, stamp, float(beams[w]), core.bearings[0, w],
                                      cfg.sensing.bearing_noise_std)
            pub_bearings[w].publish(codecs.observation_to_msg(obs, w))
            world_angle = float(wrap(core.world.geometry.beam_world_angle(beams)[w]))
            pub_beam[w].publish(codecs.beam_state_to_msg(records.BeamState(
                core.episode, core.step, stamp, float(beams[w]), world_angle, math.radians(cfg.beam.beamwidth_deg),
                int(core.missed[w])), w))

    def publish_event(event: int, steps: int, ep_seed: int):
        pub_episode.publish(codecs.episode_event_to_msg(records.EpisodeEvent(
            core.episode, event, steps, ep_seed, cfg.name, core.stamp_ns())))

    period = 1.0 / rate
    ep = first_episode
    last_episode = first_episode + episodes  # exclusive; unused when episodes <= 0
    aborted = False
    log.info(f"scenario '{cfg.name}' ({W} jammers, {M} adversaries), {mode}, seed {seed}, "
             f"episodes {episodes if episodes > 0 else 'unlimited'}")
    t_run = time.monotonic()
    try:
        while (episodes <= 0 or ep < last_episode) and not stopping["flag"]:
            ep_seed = core.start_episode(ep)
            for w in range(W):
                commands[w].clear()
            publish_clock()
            publish_event(records.EPISODE_START, 0, ep_seed)
            next_tick = time.monotonic()
            for t in range(cfg.world.episode_steps):
                core.step = t
                publish_clock()
                publish_observations()
                if mode == "lockstep":
                    spin_until(lambda t=t: all(t in commands[w] for w in range(W)), time.monotonic() + timeout)
                else:
                    next_tick += period
                    spin_until(lambda: False, next_tick)
                if stopping["flag"]:
                    aborted = True
                    break
                deltas = np.zeros(W)
                for w in range(W):
                    if mode == "lockstep":
                        c = commands[w].pop(t, None)
                    else:  # the newest command not yet applied
                        c = commands[w][max(commands[w])] if commands[w] else None
                        commands[w].clear()
                    if c is None:
                        core.missed[w] += 1
                    else:
                        deltas[w] = c.delta
                for w in range(W):  # late commands for older steps can no longer apply
                    for old in [s for s in commands[w] if s <= t]:
                        commands[w].pop(old)
                res = core.advance(deltas)
                stamp = core.stamp_ns()
                jammed_by = res.jammed[0].sum(axis=0)
                pub_status.publish(codecs.jam_status_to_msg(records.JamStatus(
                    core.episode, t, stamp, res.jammed_any[0], jammed_by, res.rewards[0], res.beams[0])))
                pub_truth.publish(codecs.ground_truth_to_msg(records.GroundTruth(
                    core.episode, t, stamp, core.world.pos[0], core.world.heading[0])))
                if marker_every > 0 and t % marker_every == 0:
                    pub_markers.publish(world_markers(cfg, core.world, stamp))
                core.global_step += 1
            if aborted:
                publish_event(records.EPISODE_ABORT, core.step, ep_seed)
                break
            core.end_episode()
            publish_clock()
            publish_event(records.EPISODE_END, cfg.world.episode_steps, ep_seed)
            s = core.metrics.summary()
            log.info(f"episode {ep} done: leader {s['leader_jammed_pct']:.1f} % follower "
                     f"{s['follower_jammed_pct']:.1f} % all {s['all_jammed_pct']:.1f} % (cumulative), "
                     f"missed commands {core.missed.tolist()}")
            ep += 1
        wall = time.monotonic() - t_run
        # let the last messages leave before the publishers go away
        spin_until(lambda: False, time.monotonic() + 0.2)
    except (KeyboardInterrupt, ExternalShutdownException):
        aborted = True
        wall = time.monotonic() - t_run
    summary = core.summary() | {"wall_s": wall, "steps_per_s": core.metrics.steps / wall if wall > 0 else None,"aborted": aborted, "episodes_completed": ep - first_episode, "mode": mode,
                                "first_episode": first_episode}
    if summary_path:
        Path(summary_path).parent.mkdir(parents=True, exist_ok=True)
        Path(summary_path).write_text(json.dumps(summary, default=float))
    log.info("summary: " + json.dumps(summary, default=float))
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
