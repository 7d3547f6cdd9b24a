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
