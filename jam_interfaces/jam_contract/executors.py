"""The executor the simulator, agent and recorder spin with (the player keeps rclpy's
SingleThreadedExecutor for its steady-clock timers), the spin loop all four share, and their
process's rclpy.init (init_node_process: SIGINT as SIGTERM).

rclpy's EventsExecutor (C++ event queue, Jazzy: rclpy.experimental) costs far less per callback
than the SingleThreadedExecutor, whose spin_once rebuilds a wait set each call; lockstep
throughput and decision latency depend on it. JAM_EXECUTOR=single selects the classic one.
"""
from __future__ import annotations

import contextlib
import functools
import os
import signal
import time
from typing import NoReturn, Optional


def init_node_process(args=None) -> None:
    """rclpy.init for a node's own process, with SIGINT handled as SIGTERM is: rclpy's handler shuts
    the context down and the spin ends between callbacks. Python's default SIGINT handler also
    raises KeyboardInterrupt wherever the main thread is: half-way through a callback, or inside
    rclpy's C++ while it converts a message, where it can surface as a RuntimeError instead (a
    landing CI's simulator exited with status 1 on "Unable to convert call argument '0' to Python
    object" after SIGINT). rclpy's C handler calls the one it replaced, Python's, which runs the
    Python-level handler set here: KeyboardInterrupt until rclpy.init has returned (a Ctrl-C
    during a slow init still ends the process, as rclpy intends), nothing after. It stays for the
    process; a test that calls a node's main in its own process restores SIGINT afterwards."""
    import rclpy

    initialized = False

    def on_sigint(signum, frame):
        if not initialized:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_sigint)
    rclpy.init(args=args)
    initialized = True


def make_executor(context=None):
    if os.environ.get("JAM_EXECUTOR", "events") != "single":
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor(context=context)
        except ImportError:
            pass
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor(context=context)


def freeze_startup_heap(gen0_threshold: int = 50_000) -> None:
    """Call once a node is built, before it spins. Every message handled allocates dozens of Python
    objects, so with the default gen-0 threshold (700) the cyclic collector runs several times per
    lockstep step, and every tenth-of-a-tenth run walks the whole heap of imported modules (torch,
    numba, rclpy): measured at 5-9 % of a node's CPU, and pauses of milliseconds. Freezing what
    start-up allocated takes it out of every collection; the higher threshold makes collections rare.
    Messages hold no reference cycles, so reference counting still frees them at once."""
    import gc

    gc.collect()
    gc.freeze()
    gc.set_threshold(gen0_threshold, 50, 100)


def raise_as_shutdown(err: RuntimeError, context_ok) -> NoReturn:
    """An rclpy call that failed (RCLError is a RuntimeError): as the signal's shutdown
    (ExternalShutdownException) if the context is down, else the error itself. rclpy shuts the
    context down from its signal thread, so a publish or an acknowledgement wait under way at that
    moment fails ("publisher's context is invalid"): that is the shutdown, and its node must stop as
    from a signal (summary written), not die with a traceback."""
    from rclpy.executors import ExternalShutdownException

    if context_ok():
        raise err
    raise ExternalShutdownException() from err


def quiet_at_shutdown(callback):
    """For a node's callbacks that publish: the signal's shutdown coming under a publish (RCLError
    "context is invalid", rclpy shuts the context down from its signal thread) ends the callback
    quietly, and spin() then stops as from the signal. Raised on, the EventsExecutor logged it as
    FATAL with a traceback on an ordinary Ctrl-C. An error while the context is up still raises."""
    @functools.wraps(callback)
    def guarded(node, *args, **kwargs):
        try:
            return callback(node, *args, **kwargs)
        except RuntimeError:
            if node.context.ok():
                raise
            return None
    return guarded


def spin(executor, until=None, wake_s: float = 0.1) -> None:
    """Spin until ``until`` (a Future) is done; ExternalShutdownException, as rclpy's own spin raises
    it, when the context shuts down first (rclpy's SIGINT / SIGTERM handlers). Built on spin_once
    because the wheels' EventsExecutor.spin() delivers no callback and ignores the shutdown
    (measured with rclpy 7.1.6), while its spin_once does both; ``wake_s`` only bounds how late a
    shutdown is noticed, callbacks run as soon as their events arrive."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    context = getattr(executor, "context", None)

    def context_ok() -> bool:
        return rclpy.ok(context=context) if context is not None else rclpy.ok()

    def finished() -> bool:
        return until is not None and until.done()

    while context_ok() and not finished():
        try:
            executor.spin_once(timeout_sec=wake_s)
        except RuntimeError as err:  # rclpy's RCLError is one
            raise_as_shutdown(err, context_ok)
    if not finished():  # a run that ended just before the signal still ended
        raise ExternalShutdownException()


@contextlib.contextmanager
def private_node(name: str, executor_kind: str = "single"):
    """A node of its own rclpy context (never rclpy's global one), with an executor: for tools that
    query the graph or call services (jam up's start-up, jam swap). Yields (node, executor); the
    context is shut down on exit. executor_kind "events" takes make_executor's choice."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node(name, context=ctx)
    executor = make_executor(context=ctx) if executor_kind == "events" else SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def call_service(client, executor, request, timeout: float, resend_s: Optional[float] = None):
    """The response to ``request``, spinning ``executor``, or None after ``timeout`` seconds (or as
    soon as the context shuts down).

    With ``resend_s``, an idempotent request is sent again after each ``resend_s`` without an answer:
    a server that answers before it has matched this client's response reader drops the answer
    (rmw_fastrtps waits 100 ms for the match, then rclpy logs "failed to send response (timeout)"),
    and discovery on a loaded machine can outlast that right after a node starts. The first answer
    to any copy counts, as soon as it comes; the copies still unanswered are forgotten."""
    from rclpy.task import Future

    answered, copies, deadline = Future(), [], time.monotonic() + timeout

    def first_answer(copy) -> None:
        if not answered.done() and copy.exception() is None:
            answered.set_result(copy.result())

    try:
        while (left := deadline - time.monotonic()) > 0:
            copies.append(client.call_async(request))
            copies[-1].add_done_callback(first_answer)
            executor.spin_until_future_complete(answered, timeout_sec=left if resend_s is None else min(left, resend_s))
            if answered.done() or resend_s is None or not executor.context.ok():
                break
        return answered.result() if answered.done() else None
    finally:
        for copy in copies:
            if not copy.done():
                client.remove_pending_request(copy)  # a late answer then completes nothing
