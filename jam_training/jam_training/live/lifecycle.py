"""Lifecycle nodes (the agents) driven through their standard services, as `jam up` starts and
stops them: <node>/change_state for each transition, <node>/get_state to check the state reached."""
from __future__ import annotations

import os
import time
from pathlib import Path


def activate_lifecycle_nodes(names: list[str], timeout: float, dead=lambda: [], log_dir: Path = Path(".")) -> None:
    """Configure, then activate, every lifecycle node in ``names`` through its standard services
    (``<node>/change_state``), and check that each reports ``active`` (``<node>/get_state``).
    RuntimeError naming the node when one does not come up, refuses a transition, or dies
    (``dead()``: the processes that have exited); AnotherSystemError, before any transition is
    sent to it, when a node of the same name already runs on the domain."""
    _drive_lifecycle_nodes(names, ("configure", "activate"), timeout, dead, log_dir, refuse_namesakes=True)


def deactivate_lifecycle_nodes(names: list[str], timeout: float, dead=lambda: [], log_dir: Path = Path(".")) -> list[str]:
    """Deactivate every lifecycle node in ``names`` (an agent then waits until its last messages
    are acknowledged) and check that each reports ``inactive``. Each node on its own: returns why
    any did not (a stop goes on whatever happens)."""
    return _drive_lifecycle_nodes(names, ("deactivate",), timeout, dead, log_dir, strict=False)


class AnotherSystemError(RuntimeError):
    """A node of the same name as one being started already runs on the domain."""


LIFECYCLE_POLL_S = 2.0  # a transition unanswered this long: get_state says whether it happened


class _LifecycleDriver:
    """Drives nodes through lifecycle transitions from a private node, each node on its own.

    A node that answers before discovery has matched this client's response reader drops the answer
    (rmw_fastrtps waits 100 ms for the match), which a loaded machine can outlast. A transition is
    not idempotent (a second configure is refused), so it is sent once; while its answer is
    missing, get_state (which is idempotent, and resent) tells whether the node has reached the
    transition's goal."""

    def __init__(self, node, executor, timeout: float, dead, log_dir: Path, refuse_namesakes: bool = False):
        self.node, self.executor, self.dead, self.log_dir = node, executor, dead, log_dir
        self.timeout, self.deadline = timeout, time.monotonic() + timeout
        self.refuse_namesakes = refuse_namesakes  # see refuse_another_system

    def fail_if_late(self, what: str) -> None:
        if self.dead():
            raise RuntimeError(f"{', '.join(self.dead())} exited before {what}; see its log in {self.log_dir}")
        if time.monotonic() > self.deadline:
            raise RuntimeError(f"{what}: no answer within {self.timeout:.0f} s; see {self.log_dir}")

    def refuse_another_system(self, name: str, get_state=None) -> None:
        """AnotherSystemError when a node named ``name`` of another system runs on the domain: a
        request to a service name reaches every server of that name, so transitions meant for this
        system's node would go to the other's too. Two signs: with ``get_state`` (before the first
        configure), a node of that name that is configured already (this system's starts
        unconfigured); and two nodes of the name in the graph (checked after each node is up, when
        this node has existed for seconds and discovery has found both)."""
        from lifecycle_msgs.msg import State

        domain = os.environ.get("ROS_DOMAIN_ID", "0")
        advice = "another system runs on this domain; stop it, or start this one with another ROS_DOMAIN_ID"
        if get_state is not None:
            state = self.state_until_answered(name, get_state)
            if state.id != State.PRIMARY_STATE_UNCONFIGURED:
                raise AnotherSystemError(f"{name} on ROS_DOMAIN_ID {domain} is {state.label} before this start-up "
                                         f"configured it: {advice}")
        namespace, _, base = name.rpartition("/")
        count = sum(1 for n, ns in self.node.get_node_names_and_namespaces() if n == base and ns == (namespace or "/"))
        if count > 1:
            raise AnotherSystemError(f"{count} nodes named {name} on ROS_DOMAIN_ID {domain}: {advice}")

    def state(self, get_state):
        """The node's lifecycle State, or None when no answer came meanwhile."""
        from lifecycle_msgs.srv import GetState

        from jam_contract.executors import call_service

        answer = call_service(get_state, self.executor, GetState.Request(), LIFECYCLE_POLL_S,
                              resend_s=LIFECYCLE_POLL_S / 2)
        return None if answer is None else answer.current_state

    def state_until_answered(self, name: str, get_state):
        """The node's lifecycle State, asked again until it answers (RuntimeError when late or dead)."""
        while (state := self.state(get_state)) is None:
            self.fail_if_late(f"{name}/get_state")
        return state

    def transition(self, change, get_state, transition_id: int, goal_id: int, label: str) -> bool:
        """Whether the node made the transition: as it answered, or - its answer lost - as get_state
        shows. The node serves get_state only between transitions (its lifecycle services share one
        mutually exclusive callback group), so a steady state other than the goal, seen twice
        LIFECYCLE_POLL_S apart, is a transition refused (not one still to come)."""
        from lifecycle_msgs.msg import State, Transition
        from lifecycle_msgs.srv import ChangeState

        future = change.call_async(ChangeState.Request(transition=Transition(id=transition_id)))
        steady = (State.PRIMARY_STATE_UNCONFIGURED, State.PRIMARY_STATE_INACTIVE, State.PRIMARY_STATE_ACTIVE,
                  State.PRIMARY_STATE_FINALIZED)
        refused_seen = 0
        try:
            while True:  # a configure loads the policy and compiles kernels: seconds
                self.executor.spin_until_future_complete(future, timeout_sec=LIFECYCLE_POLL_S)
                state = None if future.done() else getattr(self.state(get_state), "id", None)
                if future.done():  # answered (also while get_state was asked)
                    return future.result().success
                if state == goal_id:
                    return True  # made; its answer was lost
                refused_seen = refused_seen + 1 if state in steady else 0
                if refused_seen >= 2:
                    return False  # refused; its answer was lost
                self.fail_if_late(f"{change.srv_name} ({label})")
        finally:
            if not future.done():
                change.remove_pending_request(future)

    def drive(self, name: str, transitions: tuple[str, ...]) -> None:
        """Through ``transitions``, then check the node is in the last one's goal state."""
        from lifecycle_msgs.msg import State, Transition
        from lifecycle_msgs.srv import ChangeState, GetState

        ids = {"configure": Transition.TRANSITION_CONFIGURE, "activate": Transition.TRANSITION_ACTIVATE,
               "deactivate": Transition.TRANSITION_DEACTIVATE}
        goals = {"configure": State.PRIMARY_STATE_INACTIVE, "activate": State.PRIMARY_STATE_ACTIVE,
                 "deactivate": State.PRIMARY_STATE_INACTIVE}
        wanted = {State.PRIMARY_STATE_INACTIVE: "inactive", State.PRIMARY_STATE_ACTIVE: "active"}[goals[transitions[-1]]]
        change = self.node.create_client(ChangeState, f"{name}/change_state")
        get_state = self.node.create_client(GetState, f"{name}/get_state")  # matched meanwhile
        for client in (change, get_state):
            while not client.wait_for_service(timeout_sec=0.2):
                self.fail_if_late(f"the {client.srv_name} service")
        if self.refuse_namesakes:
            self.refuse_another_system(name, get_state if transitions[0] == "configure" else None)
        for label in transitions:
            if not self.transition(change, get_state, ids[label], goals[label], label):
                if self.refuse_namesakes:
                    self.refuse_another_system(name)
                raise RuntimeError(f"{name} refused to {label}; its log in {self.log_dir} says why")
        state = self.state_until_answered(name, get_state)
        if self.refuse_namesakes:
            self.refuse_another_system(name)
        if state.id != goals[transitions[-1]]:
            raise RuntimeError(f"{name} is {state.label}, not {wanted}; see {self.log_dir}")


def _drive_lifecycle_nodes(names: list[str], transitions: tuple[str, ...], timeout: float, dead, log_dir: Path,
                           strict: bool = True, refuse_namesakes: bool = False) -> list[str]:
    """Take every node through ``transitions`` to the last one's goal state; strict: RuntimeError at the
    first that does not get there, else the reasons of all that did not (see _LifecycleDriver)."""
    from jam_contract.executors import private_node

    failed: list[str] = []
    with private_node("jam_up_lifecycle") as (node, executor):
        driver = _LifecycleDriver(node, executor, timeout, dead, log_dir, refuse_namesakes)
        for name in names:
            try:
                driver.drive(name, transitions)
            except RuntimeError as err:
                if strict:
                    raise
                failed.append(str(err))
    return failed
