"""`player`: plays a bag back, as `ros2 bag play` does, without rosbag2.

Parameters (read-only: playback is set up with them at start)
    bag                  bag directory (or a single .mcap file); required
    rate                 playback speed factor (1.0 = as recorded, 2.0 = twice as fast)
    topics               topics to play; unset = every topic in the bag
    clock                publish /clock (rosgraph_msgs/Clock) with the recorded log times
    loop                 start over at the end (otherwise the node exits when done)
    start_paused         start paused; services ~/pause (std_srvs/SetBool: true pauses, false resumes),
                         ~/resume and ~/toggle_pause (std_srvs/Trigger)
    delay                seconds to wait after creating the publishers, before playing
    wait_for_subscribers then wait (up to 10 s) until every played topic has this many matched
                         subscriptions (0 = do not wait); ROS 2's own topics (/rosout,
                         /parameter_events, a lifecycle node's transition_event), which a recording
                         of every topic holds and nobody replays for, are not waited for

Messages are republished as the recorded CDR bytes in log-time order, their recorded spacing divided
by rate; each publisher offers the QoS (reliability, durability) its topic was recorded with.

Exit status: 0 when the bag was played through, 1 on a bad bag or parameter, 130 when SIGINT or
SIGTERM stopped it part-way (as a shell reports a command Ctrl-C ended, and `jam up` an interrupted
run); it then prints how many of the bag's messages were played.
"""
from __future__ import annotations

import sys

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMessage
from std_srvs.srv import SetBool, Trigger

from jam_bag import BagError, bag_info, iter_messages
from jam_bag.recorder import absolute, message_class
from jam_contract.codecs import ns_to_stamp
from jam_contract.executors import init_node_process, raise_as_shutdown, spin
from jam_contract.params import declare, refuse_unknown_parameters

CLOCK_TOPIC = "/clock"
CLOCK_PERIOD_S = 0.025  # /clock at 40 Hz in the gaps between messages (rosbag2's default rate)
PUBLISHER_DEPTH = 100
WAIT_FOR_SUBSCRIBERS_TIMEOUT_S = 10.0
ACK_TIMEOUT = Duration(seconds=1)


def publisher_qos(offered: list) -> QoSProfile:
    """Reliability and durability as recorded (reliable and volatile when nothing was)."""
    first = offered[0] if offered else {}
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=PUBLISHER_DEPTH,
        reliability=ReliabilityPolicy.BEST_EFFORT if first.get("reliability") == "best_effort"
        else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if first.get("durability") == "transient_local"
        else DurabilityPolicy.VOLATILE)


def ros_infrastructure_topic(topic: str) -> bool:
    """A topic every ROS 2 node or lifecycle node offers by itself, which no subscriber of a replay waits on."""
    return topic in ("/rosout", "/parameter_events") or topic.endswith("/transition_event")


def select_topics(requested: list, recorded, clock: bool) -> tuple[list, list, bool]:
    """(topics to play, in order; requested topics not in the bag; whether the recorded /clock is left
    out because clock:=true publishes its own). Nothing requested = every recorded topic."""
    names = [absolute(t) for t in requested] or list(recorded)
    missing = [t for t in names if t not in recorded]
    drop_clock = clock and CLOCK_TOPIC in recorded and CLOCK_TOPIC in names
    return [t for t in names if t in recorded and not (drop_clock and t == CLOCK_TOPIC)], missing, drop_clock


def clock_message(log_time: int) -> ClockMessage:
    message = ClockMessage()
    message.clock = ns_to_stamp(log_time)
    return message


class Timeline:
    """A pass's timing: the recorded log time t0 plays at steady time w0, later ones their recorded
    spacing divided by rate after it; time spent paused is not played (``resume``)."""

    def __init__(self, rate: float, t0: int, w0: int):
        self.rate, self.t0, self.w0 = rate, t0, w0

    def due(self, log_time: int) -> int:
        """Steady time at which a message is due."""
        return self.w0 + int((log_time - self.t0) / self.rate)

    def clock_time(self, now: int, next_log_time: int) -> int:
        """The log time played by steady time now, never past the next message's."""
        return min(next_log_time, self.t0 + int((now - self.w0) * self.rate))

    def resume(self, paused_ns: int) -> None:
        self.w0 += paused_ns


def interrupted_line(published: int, pass_count: int, passes: int, to_play: int) -> str:
    """How far playback got when a signal stopped it (published: in the passes before this one)."""
    played = published + pass_count
    if passes <= 1:
        return f"interrupted: {played} of {to_play} message(s) played"
    return f"interrupted in pass {passes}: {played} message(s) played ({pass_count} of {to_play} in this pass)"


class Player(Node):
    """Plays in timer callbacks on the steady clock; ``finished`` completes with the number of
    messages published once the last pass is over."""

    def __init__(self):
        super().__init__("player")
        self._declare_parameters()
        refuse_unknown_parameters(self)
        if not self.bag:
            raise ValueError("parameter 'bag' is required (-p bag:=path/to/bag)")
        self.finished = Future()
        self.published = 0
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        info = bag_info(self.bag)
        recorded = info["topics"]
        self._create_publishers(recorded)
        self.to_play = sum(recorded[topic]["count"] for topic in self.publishers_)  # in each pass
        if info["message_count"] == 0 and not info["finalized"]:
            # cut before its first chunk ended: "done, 0 published" would pass for a played bag
            raise BagError(self.bag, "no complete message in this bag (cut before its first chunk ended): "
                                     "nothing to play")
        self._pass_count, self._passes = 0, 0
        self._paused_at = self._now() if self.start_paused else None
        self._messages = self._next = None  # the pass under way and its next message
        self._matched = {topic: 0 for topic in self.publishers_ if not ros_infrastructure_topic(topic)}
        self._waiting = self.wait_for_subscribers > 0 and bool(self.publishers_)
        self._play_timer = self.create_timer(3600.0, self._play, clock=self._steady, autostart=False)
        self._clock_timer = self.create_timer(CLOCK_PERIOD_S, self._publish_clock, clock=self._steady,
                                              autostart=False) if self.clock else None
        self.create_service(SetBool, "~/pause", lambda req, resp: self._answer(resp, self._set_paused(req.data)))
        self.create_service(Trigger, "~/resume", lambda req, resp: self._answer(resp, self._set_paused(False)))
        self.create_service(Trigger, "~/toggle_pause",
                            lambda req, resp: self._answer(resp, self._set_paused(self._paused_at is None)))
        self._one_shot(self.delay, self._after_delay)
        self.get_logger().info(f"playing {self.bag} ({len(self.publishers_)} topic(s), rate {self.rate:g}"
                               f"{', paused' if self.start_paused else ''}{', loop' if self.loop else ''}"
                               f"{', /clock' if self.clock else ''})")

    def _declare_parameters(self) -> None:
        self.bag = declare(self, "bag", "", "bag directory or .mcap file")
        self.rate = declare(self, "rate", 1.0, "playback speed factor", low=0.001, high=1000.0)
        self.declare_parameter("topics", Parameter.Type.STRING_ARRAY, ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True, description="topics to play; unset = all"))
        self.topics = self.get_parameter_or("topics", Parameter("topics", value=[])).value
        self.clock = declare(self, "clock", False, "publish /clock from the log times")
        self.loop = declare(self, "loop", False, "start over at the end")
        self.start_paused = declare(self, "start_paused", False, "start paused")
        self.delay = declare(self, "delay", 0.0, "seconds to wait before playing", low=0.0, high=3600.0)
        self.wait_for_subscribers = declare(self, "wait_for_subscribers", 0, "matched subscriptions to wait for",
                                            low=0, high=1000)

    def _create_publishers(self, recorded: dict) -> None:
        names, missing, drop_clock = select_topics(self.topics, recorded, self.clock)
        for topic in missing:
            self.get_logger().warning(f"topic {topic} is not in the bag")
        if drop_clock:
            self.get_logger().warning("clock:=true - the recorded /clock is not republished")
        self.publishers_ = {}
        for topic in names:
            try:
                cls = message_class(recorded[topic]["type"])
            except (ImportError, AttributeError, ValueError) as err:
                self.get_logger().warning(f"{topic}: message type {recorded[topic]['type']!r} not installed "
                                          f"({err}); skipped")
                continue
            events = PublisherEventCallbacks(matched=lambda status, t=topic: self._on_matched(t, status))
            self.publishers_[topic] = self.create_publisher(
                cls, topic, publisher_qos(recorded[topic]["offered_qos_profiles"]), event_callbacks=events)
        self.clock_publisher = self.create_publisher(ClockMessage, CLOCK_TOPIC, 10) if self.clock else None

    def _now(self) -> int:
        return self._steady.now().nanoseconds

    def _one_shot(self, seconds: float, callback) -> None:
        def fire():
            timer.cancel()
            self.destroy_timer(timer)
            callback()
        timer = self.create_timer(seconds, fire, clock=self._steady)

    # -- start: after the delay, once the subscribers are there (or the wait timed out) -----------
    def _after_delay(self) -> None:
        if self._waiting:
            self._one_shot(WAIT_FOR_SUBSCRIBERS_TIMEOUT_S, self._wait_timed_out)
            self._on_matched(None, None)
        else:
            self._begin_pass()

    def _on_matched(self, topic, status) -> None:
        if topic in self._matched:
            self._matched[topic] = status.current_count
        if self._waiting and all(n >= self.wait_for_subscribers for n in self._matched.values()):
            self._waiting = False
            self._begin_pass()

    def _wait_timed_out(self) -> None:
        if self._waiting and self._messages is None:
            self.get_logger().warning(f"timed out waiting for {self.wait_for_subscribers} subscriber(s) on every "
                                      "topic; playing")
            self._waiting = False
            self._begin_pass()

    # -- playback ---------------------------------------------------------------------------------
    def _begin_pass(self) -> None:
        first_pass, self._pass_count = self._messages is None, 0
        self._passes += 1
        self._messages = iter_messages(self.bag, list(self.publishers_))
        if first_pass and self._messages.truncated:
            self.get_logger().warning(f"bag is not finalized: {self._messages.dropped_bytes} bytes of an "
                                      "incomplete last record skipped")
        self._next = next(self._messages, None) if self.publishers_ else None  # no topics would mean all
        self._timeline = Timeline(self.rate, self._next[2] if self._next else 0,
                                  self._paused_at if self._paused_at is not None else self._now())
        self._last_clock = None
        self._schedule()
        if self._clock_timer is not None:
            self._clock_timer.reset()

    def _schedule(self) -> None:
        if self._next is None:
            self._end_of_pass()
        elif self._paused_at is None:
            self._play_timer.timer_period_ns = max(1, self._timeline.due(self._next[2]) - self._now())
            self._play_timer.reset()

    def _play(self) -> None:
        self._play_timer.cancel()
        now = self._now()
        while self._next is not None and self._paused_at is None and self._timeline.due(self._next[2]) <= now:
            topic, _, log_time, data = self._next
            if self.clock_publisher is not None and log_time != self._last_clock:
                self._publish_clock(log_time)
            self.publishers_[topic].publish(data)
            self._pass_count += 1
            self._next = next(self._messages, None)
        self._schedule()

    def _end_of_pass(self) -> None:
        self.published += self._pass_count
        if self.loop and self._pass_count:
            self._begin_pass()
            return
        for timer in (self._play_timer, self._clock_timer):
            if timer is not None:
                timer.cancel()
        if not self.finished.done():
            self.finished.set_result(self.published)

    def _publish_clock(self, log_time=None) -> None:
        """Publish a log time; from the clock timer, the time played so far (never past the next message)."""
        if log_time is None:
            if self._next is None or self._paused_at is not None:
                return
            log_time = self._timeline.clock_time(self._now(), self._next[2])
        self.clock_publisher.publish(clock_message(log_time))
        self._last_clock = log_time

    def _set_paused(self, paused: bool) -> str:
        if paused and self._paused_at is None:
            self._paused_at = self._now()
            self._play_timer.cancel()
        elif not paused and self._paused_at is not None:
            paused_ns, self._paused_at = self._now() - self._paused_at, None
            if self._messages is not None:  # a pass under way: the time spent paused is not played
                self._timeline.resume(paused_ns)
                self._schedule()
        return "paused" if paused else "playing"

    def _answer(self, response, state: str):
        response.success, response.message = True, state
        self.get_logger().info(state)
        return response

    def interrupted_line(self) -> str:
        """How far playback got when a signal stopped it."""
        return interrupted_line(self.published, self._pass_count, self._passes, self.to_play)

    def wait_for_acks(self) -> None:
        """Until reliable subscribers have received everything published (at most 1 s per topic)."""
        for publisher in self.publishers_.values():
            try:
                publisher.wait_for_all_acked(ACK_TIMEOUT)
            except RuntimeError as err:  # a signal may have shut the context down meanwhile
                raise_as_shutdown(err, self.context.ok)


def main(args=None) -> int:
    init_node_process(args)
    try:
        player = Player()
    except (BagError, ValueError, ParameterException) as err:
        print(f"player: error: {err}", file=sys.stderr)
        rclpy.try_shutdown()
        return 1
    code = 0
    try:
        executor = SingleThreadedExecutor()  # what rclpy.spin_until_future_complete uses
        executor.add_node(player)
        spin(executor, until=player.finished)
        player.wait_for_acks()
        player.get_logger().info(f"done: {player.published} message(s) published")
    except ExternalShutdownException:  # SIGINT / SIGTERM: rclpy's handlers shut the context down
        if not player.finished.done():  # stopped part-way (a signal while acknowledgements came in: played)
            # rclpy's logging has shut down with the context: straight to stderr
            print(f"player: {player.interrupted_line()}", file=sys.stderr, flush=True)
            code = 130
    finally:
        player.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
