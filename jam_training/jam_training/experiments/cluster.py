"""Running experiment jobs (training runs, evaluations) as Ray tasks: on a local Ray sized to this
machine, or on an existing cluster (``address``: ``auto`` or ``ray://HOST:PORT``).

A job is a pure function of its arguments (a configuration as a dict, a seed, an output directory)
that writes its files under that directory and returns a small summary. Results therefore land
where the driver asked: on a cluster, ``--results`` must be a path that every node sees (a shared
filesystem), as Ray Tune's ``storage_path`` is; the multi-host test checks it. A job killed with its
worker (node loss, SIGKILL, OOM) is retried by Ray and resumes from its checkpoint; a job that raises
(an invalid configuration) fails alone and its error goes to the summary.

Ray is imported here only, and lazily: the nodes and `jam up` never pay for it.
"""
from __future__ import annotations

import fnmatch
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Sequence


@dataclass
class Job:
    name: str  # e.g. paper_2v2/mappo_best/seed0 (what --place patterns match)
    fn: Callable[..., Any]  # a module-level function: Ray ships it by reference
    kwargs: dict
    resources: dict = field(default_factory=dict)


@dataclass
class JobResult:
    name: str
    ok: bool
    value: Any = None
    error: str = ""
    seconds: float = 0.0


STOP_GRACE_S = 30.0  # for the running jobs to write their checkpoints after Ctrl-C (an update and a save take ~1 s)


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a run of jobs: ``results`` holds what had finished; ``stopped`` names the jobs
    that were running and stopped cleanly (a training run writes its checkpoint then, as jam train
    does), ``killed`` those that did not stop within STOP_GRACE_S or were killed by a second Ctrl-C
    (a training run resumes from its last periodic checkpoint)."""

    def __init__(self, results: list[JobResult], stopped: Sequence[str] = (), killed: Sequence[str] = ()):
        super().__init__("interrupted")
        self.results, self.stopped, self.killed = results, list(stopped), list(killed)

    def lines(self, prefix: str) -> list[str]:
        lines = [f"{prefix}: interrupted; {sum(r.ok for r in self.results)} job(s) had finished and are kept"]
        failed = [r.name for r in self.results if not r.ok]
        if failed:
            lines.append(f"{prefix}: {len(failed)} job(s) failed: {', '.join(failed)}")
        if self.stopped:
            lines.append(f"{prefix}: {len(self.stopped)} running job(s) stopped, each training run at a checkpoint of "
                         f"its last whole update if it had one ({', '.join(self.stopped)}): the same command resumes "
                         "them")
        if self.killed:
            lines.append(f"{prefix}: {len(self.killed)} job(s) killed before they stopped ({', '.join(self.killed)}): "
                         "the same command resumes them from their last periodic checkpoint")
        return lines


def _stop_jobs(ray, pending: dict) -> tuple[list[JobResult], list[str], list[str]]:
    """After Ctrl-C: ask every running job to stop (Ray's non-forced cancel is a SIGINT in the task,
    which train_run turns into a checkpoint of its last whole update) and wait up to STOP_GRACE_S;
    what is still running then, or at any further Ctrl-C, is killed. Returns the jobs that ended
    meanwhile (finished, or failed on their own), and the names of those stopped and of those killed."""
    from ray.exceptions import TaskCancelledError

    ended, stopped = [], []
    try:
        for ref in pending:
            ray.cancel(ref, force=False)
        print(f"stopping: {len(pending)} running job(s) (training runs write their checkpoints); "
              "Ctrl-C again to kill them now", file=sys.stderr, flush=True)
        ray.wait(list(pending), num_returns=len(pending), timeout=STOP_GRACE_S)
        for ref in list(pending):
            if not ray.wait([ref], timeout=0)[0]:
                continue
            _, job, t0 = pending.pop(ref)
            try:
                ended.append(JobResult(job.name, True, ray.get(ref), seconds=time.monotonic() - t0))
            except TaskCancelledError:  # it stopped as asked
                stopped.append(job.name)
            except Exception as err:  # noqa: BLE001 - it failed on its own meanwhile: reported as a failure
                ended.append(JobResult(job.name, False, error=_reason(err), seconds=time.monotonic() - t0))
    except KeyboardInterrupt:  # another Ctrl-C: what is left is killed below
        pass
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
    return ended, stopped, [job.name for _, job, _ in pending.values()]


def placement(patterns: Optional[list[str]]) -> Callable[[str], dict]:
    """['PATTERN=RESOURCE', ...] -> job name -> Ray custom resources (a small share of RESOURCE, so
    pinning a job to the nodes that offer RESOURCE does not also limit how many run there)."""
    rules = []
    for item in patterns or []:
        pattern, sep, resource = item.partition("=")
        if not sep or not pattern or not resource:
            raise ValueError(f"--place '{item}' is not PATTERN=RESOURCE (e.g. '*/seed1=worker_node')")
        rules.append((pattern, resource))
    return lambda name: {r: 0.001 for p, r in rules if fnmatch.fnmatch(name, p)}


class AfterJobs:
    """Jobs that wait for others, as Cluster.run's ``then``: ``make(key, failed)`` is called once for
    each key, as soon as every job it waits for has ended (at once for a key that waits for none),
    with the names of the jobs that failed so far. It returns the key's job; or, when there is
    nothing to run, the key's value itself (a saved evaluation still current), or None."""

    def __init__(self, waits: list[tuple[Any, set[str]]], make: Callable[[Any, set[str]], Any]):
        self._waiting = [(key, set(names)) for key, names in waits]
        self._order = [key for key, _ in waits]
        self._make = make
        self._values: dict[Any, Any] = {}  # key -> the value make() gave instead of a job
        self.failed: set[str] = set()
        self.key_of: dict[str, Any] = {}  # the name of each job made -> its key

    def __call__(self, finished: Optional[JobResult] = None) -> list[Job]:
        if finished is not None:
            if not finished.ok:
                self.failed.add(finished.name)
            for _, names in self._waiting:
                names.discard(finished.name)
        ready = [key for key, names in self._waiting if not names]
        self._waiting = [(key, names) for key, names in self._waiting if names]
        jobs = []
        for key in ready:
            made = self._make(key, self.failed)
            if isinstance(made, Job):
                jobs.append(made)
                self.key_of[made.name] = key
            elif made is not None:
                self._values[key] = made
        return jobs

    def waiting(self) -> int:
        """Keys still waiting: at most one job each is still to come."""
        return len(self._waiting)

    def values(self, results: list[JobResult]) -> list:
        """Each key's value, in the order of the keys: make()'s own, or its job's result if it succeeded."""
        values = {**self._values, **{self.key_of[r.name]: r.value for r in results if r.ok and r.name in self.key_of}}
        return [values[key] for key in self._order if key in values]


class Cluster:
    """A connection to Ray for the length of a ``with`` block; a local Ray started here stops at its end."""

    def __init__(self, address: Optional[str] = None, num_cpus: Optional[int] = None):
        self.address = address
        self.num_cpus = num_cpus

    def __enter__(self) -> "Cluster":
        import logging

        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # never phones home
        # Ray nices its workers to 15 by default: beside any other busy process on the machine they
        # starve. A local Ray started here runs them at normal priority.
        os.environ.setdefault("RAY_worker_niceness", "0")
        if not self.address and "ray" not in sys.modules:
            # A local Ray is a single-node cluster: this makes Ray take the loopback address for it
            # (otherwise it binds and dials the host's own interface address). Read at import.
            os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
        import ray

        self.ray = ray
        self.started_here = not ray.is_initialized()
        if self.started_here:
            kwargs: dict = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING,
                            "configure_logging": True}
            if self.address:
                ray.init(address=self.address, **kwargs)
            else:
                ray.init(num_cpus=self.num_cpus or os.cpu_count() or 1, **kwargs)
        return self

    def __exit__(self, *exc) -> None:
        if self.started_here:
            self.ray.shutdown()

    def cpus(self) -> int:
        return max(1, int(self.ray.cluster_resources().get("CPU", 1)))

    def run(self, jobs: list[Job], workers: Optional[int] = None, progress: bool = True, unit: str = "job",
            then: Optional[Callable[[JobResult], list[Job]]] = None) -> list[JobResult]:
        """Every job, at most ``workers`` at a time (default: the cluster's CPUs); results in job order.
        ``then(result)``, called as each job ends, may return jobs that depend on it (a cell's evaluation
        once its last seed is trained): they run next, before the jobs still queued, and their results
        follow the others'."""
        ray = self.ray
        from tqdm import tqdm

        workers = workers or self.cpus()
        remote_of: dict = {}
        queue = list(enumerate(jobs))
        pending: dict = {}  # ObjectRef -> (index, job, start time)
        results: list[Optional[JobResult]] = [None] * len(jobs)
        # the total counts from the start the jobs then() is still to make (a cell's evaluation): it
        # grew as they were made; it shrinks only for a key that needs no job after all
        still_to_come = then.waiting if isinstance(then, AfterJobs) else (lambda: 0)
        bar = tqdm(total=len(jobs) + still_to_come(), unit=unit, disable=not progress or not jobs, file=sys.stderr,
                   dynamic_ncols=True)
        try:
            while queue or pending:
                while queue and len(pending) < workers:
                    i, job = queue.pop(0)
                    if job.fn not in remote_of:
                        # system failures (a killed worker, a lost node) are retried; exceptions are not
                        remote_of[job.fn] = ray.remote(num_cpus=1, max_retries=3, retry_exceptions=False)(job.fn)
                    ref = remote_of[job.fn].options(resources=job.resources or None).remote(**job.kwargs)
                    pending[ref] = (i, job, time.monotonic())
                done, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
                for ref in done:
                    i, job, t0 = pending.pop(ref)
                    seconds = time.monotonic() - t0
                    try:
                        results[i] = JobResult(job.name, True, ray.get(ref), seconds=seconds)
                        bar.write(f"  done   {job.name} in {seconds:.0f} s", file=sys.stderr)
                    except Exception as err:  # noqa: BLE001 - a job's own error, reported, never fatal
                        results[i] = JobResult(job.name, False, error=_reason(err), seconds=seconds)
                        bar.write(f"  FAILED {job.name}: {results[i].error}", file=sys.stderr)
                    bar.update(1)
                    with tqdm.external_write_mode(file=sys.stderr):  # what then() logs does not garble the bar
                        follow = then(results[i]) if then else []
                    if follow:
                        queue[:0] = [(len(results) + k, j) for k, j in enumerate(follow)]
                        results += [None] * len(follow)
                    if bar.total != len(results) + still_to_come():
                        bar.total = len(results) + still_to_come()
                        bar.refresh()
        except KeyboardInterrupt:
            bar.close()
            finished, stopped, killed = _stop_jobs(ray, pending)
            results += finished
            raise SweepInterrupted([r for r in results if r is not None], stopped, killed) from None
        bar.close()
        return [r for r in results if r is not None]


def run_jobs(address: Optional[str], jobs: list[Job], workers: Optional[int], progress: bool,
             then: Callable[[JobResult], list[Job]], log: Callable[[str], None], plan: str) -> list[JobResult]:
    """Cluster(address).run(jobs, ...) after logging ``plan`` with how many run at a time, reaching Ray
    only when there is a job to run: a sweep that finds everything done ends at once, starts no local
    Ray and needs no cluster (so a wrong address goes unnoticed then: nothing is sent to it)."""
    if not jobs:
        log(f"{plan}, nothing to evaluate")
        return []
    with Cluster(address) as cluster:
        log(f"{plan}, {workers or cluster.cpus()} at a time")
        return cluster.run(jobs, workers, progress, unit="job", then=then)


def _reason(err: Exception) -> str:
    """The job's own exception message, without Ray's wrapping traceback."""
    cause = getattr(err, "cause", None)
    if cause is not None:
        return f"{type(cause).__name__}: {cause}"
    return f"{type(err).__name__}: {str(err).strip().splitlines()[-1] if str(err).strip() else ''}"
