"""The executor every node of the system spins with.

rclpy's EventsExecutor (C++ event queue, Jazzy: rclpy.experimental) costs far less per callback
than the SingleThreadedExecutor, whose spin_once rebuilds a wait set each call; lockstep
throughput and decision latency depend on it. JAM_EXECUTOR=single selects the classic one.
"""
from __future__ import annotations

import os


def make_executor(context=None):
    if os.environ.get("JAM_EXECUTOR", "events") != "single":
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor(context=context)
        except ImportError:
            pass
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor(context=context)


def spin(executor, until=None, wake_s: float = 0.1) -> None:
    """Spin until the context shuts down (rclpy's SIGINT / SIGTERM handlers) or ``until`` (a Future)
    is done. Built on spin_once because the wheels' EventsExecutor.spin() delivers no callback and
    ignores the shutdown (measured with rclpy 7.1.6), while its spin_once does both; ``wake_s`` only
    bounds how late a shutdown is noticed, callbacks run as soon as their events arrive."""
    import rclpy

    context = getattr(executor, "context", None)
    while (rclpy.ok(context=context) if context is not None else rclpy.ok()) and not (until is not None and until.done()):
        executor.spin_once(timeout_sec=wake_s)
