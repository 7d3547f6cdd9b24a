"""`jam up`'s supervision, as `launch` does with ``respawn``: an agent or the recorder that dies is
started again, a bounded number of times, after a growing back-off; the run goes on meanwhile (a
lockstep simulator holds a missing agent's beam and counts the misses).

- An agent is restarted with ``autostart:=true``: it configures and activates itself, as it does when
  started by hand, and rejoins the running episode from its Bearings. Start-up drove the same
  parameters through configure and activate already, so there is nothing left to check from
  outside, and the supervisor never blocks on a lifecycle call while it watches the others.
- The recorder cannot reopen its bag (the killed one's last file is unfinalized; `jam bag recover`
  finalizes it). Its n-th restart records into the sibling directory ``<record>.<n>`` (the next free
  one if that exists and is not empty); every bag directory written is listed.
- The simulator is not restarted (a new one would start its episodes again): when it fails, the run
  fails with the simulator's own error.
"""
from __future__ import annotations

import contextlib
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional


class StartupError(RuntimeError):
    """The system did not come up; the message names the cause (a node's own error when it exited)."""


class UpError(RuntimeError):
    """`jam up` failed (start-up, the simulator, or a node out of restarts); ``result`` is the run's
    summary so far (episodes done, missed commands, restarts, bags)."""

    def __init__(self, message: str, result: dict):
        super().__init__(message)
        self.result = result


ERROR_MARKS = ("[FATAL]", "[ERROR]", "error:", "Error:")


def log_errors(path: Optional[Path], lines: int = 3) -> list[str]:
    """The last ``lines`` FATAL/ERROR lines of a node's log: its own words on why it failed."""
    try:
        text = Path(path).read_text(errors="replace").splitlines() if path else []
    except OSError:
        return []
    return [t.strip() for t in text if any(m in t for m in ERROR_MARKS)][-lines:]


def describe_exit(key: str, code: Optional[int], log: Optional[Path]) -> str:
    """'<key> exited with status N: <its error lines> (log: ...)', or '<key> was killed by SIGKILL ...'."""
    how = f"exited with status {code}"
    if code is not None and code < 0:
        with contextlib.suppress(ValueError):
            how = f"was killed by {signal.Signals(-code).name}"
    said = log_errors(log)
    if not said and log is not None and code and code > 0:  # no error line: the end of its log is the best clue
        with contextlib.suppress(OSError):
            said = [t.strip() for t in Path(log).read_text(errors="replace").splitlines() if t.strip()][-2:]
    return f"{key} {how}" + (": " + " | ".join(said) if said else "") + (f" (log: {log})" if log else "")


def output_dir_problem(path: Path) -> Optional[str]:
    """The recorder's own refusal, checked before anything starts: None if ``path`` can be a new bag."""
    path = Path(path)
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        return f"{path}: output directory already exists and is not empty"
    return None


def sibling_bag(record: Path, n: int) -> Path:
    """``<record>.<n>``, or the first ``<record>.<m>`` (m > n) that is absent or empty."""
    record = Path(record)
    while output_dir_problem(record.with_name(f"{record.name}.{n}")):
        n += 1
    return record.with_name(f"{record.name}.{n}")


@dataclass(frozen=True)
class RestartPolicy:
    """At most ``max_restarts`` restarts per node and run; the n-th waits ``backoff_s[n-1]`` s (the
    last value for any later one)."""
    max_restarts: int = 3
    backoff_s: tuple = (0.5, 1.0, 2.0)

    def delay(self, restarts_so_far: int) -> float:
        return self.backoff_s[min(restarts_so_far, len(self.backoff_s) - 1)] if self.backoff_s else 0.0


class Supervisor:
    """Watches a launcher.System's agents and recorder; ``check()`` (called every ~0.1 s) restarts the
    dead ones when their back-off is over and returns an error once a node is out of restarts."""

    SUPERVISED = ("agent", "recorder")

    def __init__(self, system, policy: RestartPolicy = RestartPolicy(), progress: Optional[Callable] = None,
                 hold: Optional[Callable[[bool], bool]] = None, recorder_ready: Optional[Callable[[], bool]] = None,
                 team_policy: Optional[Callable[[list[str]], Optional[str]]] = None):
        """``hold(True/False)`` pauses and resumes the simulator while the recorder is away (so that
        nothing runs unrecorded; False: the simulator did not answer), ``recorder_ready()`` waits until a restarted recorder hears everyone,
        ``team_policy(agent node names)`` is the policy file those agents act with now (None: unknown):
        a restarted agent takes it, not the one the run started with (a `jam swap` may have replaced it)."""
        self.hold = hold or (lambda paused: True)
        self.team_policy = team_policy or (lambda agents: None)
        self.known_team_policy: Optional[str] = None  # the last answer of team_policy
        self.recorder_ready = recorder_ready or (lambda: True)
        self.system = system
        self.policy = policy
        self.progress = progress or (lambda message: None)
        self.specs = {system.key(s): s for s in system.plan if s.executable in self.SUPERVISED}
        self.restarts = {key: 0 for key in self.specs}
        self.due: dict[str, float] = {}  # node -> when its restart is due
        self.failures: list[str] = []  # every death seen, in order
        self.given_up: set[str] = set()
        recorder = next((s for s in system.plan if s.executable == "recorder"), None)
        self.record = Path(recorder.parameters["output"]) if recorder is not None else None
        self.bags: list[str] = [str(self.record)] if self.record is not None else []

    def check(self) -> Optional[str]:
        """Restart what is due; the error (once) when a node has died with no restart left."""
        now, error = time.monotonic(), None
        for key in self.specs:
            p = self.system.procs.get(key)
            if p is None or key in self.due or key in self.given_up or p.poll() is None:
                continue
            why = self.system.failure(key)
            self.failures.append(why)
            n = self.restarts[key]
            if n >= self.policy.max_restarts:
                self.given_up.add(key)
                error = error or f"{why}; gave up after {n} restart(s)"
                continue
            if self.specs[key].executable == "recorder" and not self.hold(True):  # until the new one is ready
                self.progress("the simulator did not answer its ~/pause: the run goes on unrecorded until the "
                              "restarted recorder is ready")
            delay = self.policy.delay(n)
            self.due[key] = now + delay
            self.progress(f"{why}; restarting it in {delay:g} s ({n + 1} of at most {self.policy.max_restarts})")
        for key, when in list(self.due.items()):
            if now >= when:
                del self.due[key]
                self.restart(key)
        return error

    def restart(self, key: str) -> None:
        spec = self.specs[key]
        self.system.stop(key)  # reaps it and kills whatever is left of its process group
        n = self.restarts[key] = self.restarts[key] + 1
        overrides: dict = {}
        if spec.executable == "agent":
            overrides["autostart"] = True
            others = [s.fully_qualified_name for k, s in self.specs.items() if k != key and s.executable == "agent"
                      and k not in self.due and (p := self.system.procs.get(k)) is not None and p.poll() is None]
            answer = self.team_policy(others) if others else None
            if answer is not None:
                self.known_team_policy = answer
            elif self.known_team_policy is not None:
                self.progress(f"{key}: no running agent says which policy the team acts with; it restarts with "
                              f"the last one they named, {self.known_team_policy}")
            elif others:
                self.progress(f"{key}: the policy the other agents act with is unknown (no answer, or they differ); "
                              "it restarts with the run's own")
            if self.known_team_policy is not None:
                overrides["policy_path"] = self.known_team_policy
        else:
            bag = sibling_bag(self.record, n)
            overrides["output"] = str(bag)
            self.bags.append(str(bag))
        self.system.start(spec, overrides, log_name=f"{key}.{n}.log")
        where = f", recording into {overrides['output']}" if "output" in overrides else ""
        self.progress(f"restarted {key} (restart {n}){where}; log {self.system.logs[key]}")
        if spec.executable == "recorder":
            if not self.recorder_ready():
                self.progress(f"{key} is not ready; the run goes on without a full recording")
            if not (self.hold(False) or self.hold(False)):  # once more: a held run left paused would never end
                self.progress("the simulator did not answer its ~/pause to resume: it may stay held")
