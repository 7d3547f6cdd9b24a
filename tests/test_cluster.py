"""Sweeps and evaluation as Ray tasks: local Ray, resumability, failures, Ctrl-C, bit-identical results."""
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from jam_sim.config import load_scenario
from jam_training.evaluation.evaluate import evaluate
from jam_training.experiments.evaluations import evaluate_on_ray
from jam_training.experiments.sweep import run_sweep
from jam_training.learning.train import train_run

TINY = {"world.episode_steps": 40, "filter.num_particles": 64, "training.episodes_per_update": 2,
        "training.checkpoint_every": 1}
ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.ray


@pytest.fixture(scope="module")
def local_ray():
    from jam_training.experiments.cluster import Cluster

    saved = dict(os.environ)
    with Cluster(num_cpus=2) as cluster:  # the project's own local set-up: single node, on loopback
        assert cluster.ray.util.get_node_ip_address() == "127.0.0.1"
        yield cluster.ray
    os.environ.clear()
    os.environ.update(saved)


def _jam(*args) -> list[str]:
    return [sys.executable, "-m", "jam_training.cli", *args]


def _env() -> dict:
    # the subprocess imports the source tree, as the in-process tests do
    paths = [str(ROOT / p) for p in ("jam_interfaces", "jam_sim", "jam_agent", "jam_training")]
    return {**os.environ, "PYTHONPATH": os.pathsep.join(paths + [os.environ.get("PYTHONPATH", "")]),
            "RAY_USAGE_STATS_ENABLED": "0"}


def _ray_task_processes(name: str, driver: int) -> list[psutil.Process]:
    """The Ray worker processes of ``driver``'s own local Ray that run a task of function ``name``
    (their title is ray::name); other Rays on the machine are none of this test's business."""
    out = []
    try:
        family = psutil.Process(driver).children(recursive=True)
    except psutil.NoSuchProcess:
        return out
    for p in family:
        try:
            if any(f"ray::{name}" in part for part in p.cmdline()):
                out.append(p)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            pass
    return out


def test_a_cell_on_ray_is_bit_identical_to_the_in_process_run(local_ray, tmp_path):
    cfg = load_scenario("paper_2v2", TINY)
    direct = train_run(cfg, "mappo", 3, tmp_path / "direct", episodes=4, progress=False)
    result = run_sweep(["paper_2v2"], [None], ["mappo"], [3], 4, eval_episodes=2, workers=1, root=tmp_path / "ray",
                       overrides=TINY, log=lambda s: None, progress=False)
    ray_done = json.loads((tmp_path / "ray" / "paper_2v2" / "mappo" / "seed3" / "done.json").read_text())
    assert ray_done["policy_version"] == direct["policy_version"]
    assert (tmp_path / "ray" / "paper_2v2" / "mappo" / "seed3" / "curve.csv").read_text().splitlines()[1].split(",")[:12] \
        == (tmp_path / "direct" / "curve.csv").read_text().splitlines()[1].split(",")[:12]
    assert result.failures == [] and result.trained == 1


def test_an_invalid_cell_fails_alone_with_its_error_in_the_summary(local_ray, tmp_path):
    result = run_sweep(["paper_2v2"], [None, -1.0], ["mappo"], [0], 2, eval_episodes=2, workers=2, root=tmp_path,
                       overrides=TINY, log=lambda s: None, progress=False)
    assert [f.name for f in result.failures] == ["paper_2v2_pm-1/mappo/seed0"]
    assert "sensing.bearing_noise_std" in result.failures[0].error
    assert (tmp_path / "paper_2v2" / "mappo" / "seed0" / "done.json").exists()  # the valid cell went on
    assert [r["key"] for r in result.evaluations] == ["paper_2v2"]
    assert any("FAILED" in line for line in result.summary_lines())


def test_evaluation_on_ray_gives_the_same_numbers(local_ray):
    cfg = load_scenario("paper_2v2", {"world.episode_steps": 30})
    here = evaluate(cfg, "heuristic", 3, 2, progress=False)
    there = evaluate_on_ray(cfg, "heuristic", 3, 2, progress=False, workers=2)
    assert here["per_seed"] == there["per_seed"] and here["all_jammed_pct"] == there["all_jammed_pct"]


def test_after_jobs_makes_each_job_once_when_what_it_waits_for_has_ended():
    from jam_training.experiments.cluster import AfterJobs, Job, JobResult

    made = []

    def make(key, failed):
        made.append((key, sorted(failed)))
        return None if key == "skip" else Job(f"eval/{key}", print, {})

    after = AfterJobs([("a", {"a/0", "a/1"}), ("b", {"b/0"}), ("baseline", set()), ("skip", set())], make)
    assert after.waiting() == 4
    assert [j.name for j in after()] == ["eval/baseline"]  # waits for nothing: at once; None: no job
    assert after.waiting() == 2
    assert after(JobResult("a/0", True)) == []
    assert [j.name for j in after(JobResult("b/0", False))] == ["eval/b"]  # made with the failure to see
    assert [j.name for j in after(JobResult("a/1", True))] == ["eval/a"]
    assert after.waiting() == 0
    assert after(JobResult("eval/a", True)) == []  # nothing is made twice
    assert made == [("baseline", []), ("skip", []), ("b", ["b/0"]), ("a", ["b/0"])]
    assert after.key_of == {"eval/baseline": "baseline", "eval/b": "b", "eval/a": "a"}
    # each key's value in the keys' order: its job's result if it succeeded ("b" failed, "skip" had none)
    assert after.values([JobResult("eval/a", True, "A"), JobResult("eval/b", False), JobResult("eval/baseline", True, "B")]) \
        == ["A", "B"]
    saved = AfterJobs([("x", set())], lambda key, failed: {"saved": key})  # no job: make()'s own value
    assert saved() == [] and saved.values([]) == [{"saved": "x"}]


def test_the_progress_total_counts_the_evaluations_to_come_from_the_start(local_ray, capsys):
    """The third walkthrough: the bar's total grew from 2 to 3 when the cell's evaluation was made."""
    from jam_training.experiments.cluster import AfterJobs, Cluster, Job

    trained = [Job(f"cell/seed{s}", json.dumps, {"obj": s}) for s in (0, 1)]
    evaluation = AfterJobs([("cell", {"cell/seed0", "cell/seed1"})], lambda key, failed: Job("cell/eval", json.dumps, {"obj": key}))
    with Cluster() as cluster:  # joins the module's local Ray
        results = cluster.run(evaluation() + trained, workers=1, progress=True, then=evaluation)
    assert [r.name for r in results] == ["cell/seed0", "cell/seed1", "cell/eval"] and all(r.ok for r in results)
    totals = {int(m) for m in re.findall(r"\b\d+/(\d+) ", capsys.readouterr().err)}
    assert totals == {3}, totals


def test_a_cell_is_evaluated_as_soon_as_its_seeds_are_trained(local_ray, tmp_path):
    """A long sweep leaves each finished cell's evaluation behind, to commit, while it goes on: with
    one worker, the first cell's evaluation runs before the second cell trains."""
    result = run_sweep(["paper_2v2"], [None, 0.2], ["mappo"], [0], 2, eval_episodes=2, workers=1, root=tmp_path,
                       overrides=TINY, log=lambda s: None, progress=False)
    first = tmp_path / "paper_2v2" / "mappo"
    second = tmp_path / "paper_2v2_pm0.2" / "mappo"
    assert (first / "eval_mappo.json").stat().st_mtime_ns < (second / "seed0" / "done.json").stat().st_mtime_ns
    assert [(r["key"], r["strategy"]) for r in result.evaluations] == [("paper_2v2", "mappo"), ("paper_2v2_pm0.2", "mappo")]
    assert result.trained == 2 and result.failures == []


def test_an_ablation_row_is_evaluated_as_soon_as_its_seeds_are_trained(local_ray, tmp_path):
    from jam_training.experiments.ablation import run_ablation

    rows, failures = run_ablation("paper_2v2", [0], 2, 2, workers=1, root=tmp_path,
                                  only=["paper_recipe", "best_recipe"], log=lambda s: None, progress=False)
    assert failures == []
    assert [r["row"] for r in rows] == ["paper recipe", "best recipe"]
    cell = tmp_path / "paper_2v2"
    assert (cell / "paper_recipe" / "eval.json").stat().st_mtime_ns < (
        cell / "best_recipe" / "seed0" / "done.json").stat().st_mtime_ns
    again, _ = run_ablation("paper_2v2", [0], 2, 2, workers=1, root=tmp_path, only=["paper_recipe", "best_recipe"],
                            log=lambda s: None, progress=False)  # nothing to train or evaluate: the saved rows
    assert [r["all_jammed_pct"]["mean"] for r in again] == [r["all_jammed_pct"]["mean"] for r in rows]


@pytest.mark.slow
def test_jam_sweep_on_local_ray_then_nothing_to_do(tmp_path):
    """The issue's own command: two cells on a local Ray; the second run finds them finished and,
    with nothing to run, reaches no cluster (its address is a port nothing listens on)."""
    sets = [a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]  # small episodes: the Ray part is tested
    cmd = _jam("sweep", "--strategies", "mappo", "--seeds", "0,1", "--episodes", "20", "--workers", "2",
               "--results", str(tmp_path), "--eval-episodes", "2", "--json", *sets)
    first = subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-2000:]
    assert json.loads(first.stdout)["trained"] == 2
    stamps = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()}
    second = subprocess.run(cmd + ["--address", "127.0.0.1:9"], env=_env(), capture_output=True, text=True,
                            timeout=600)
    assert second.returncode == 0, second.stderr[-2000:]
    assert "0 training run(s) to do, nothing to evaluate" in second.stderr
    assert json.loads(second.stdout)["trained"] == 0
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()} == stamps


@pytest.mark.slow
def test_a_killed_worker_is_retried_and_resumes_from_its_checkpoint(tmp_path):
    sets = [a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]
    cmd = _jam("sweep", "--strategies", "mappo", "--seeds", "0", "--episodes", "200", "--workers", "1",
               "--results", str(tmp_path / "ray"), "--eval-episodes", "2", "--json", *sets)
    p = subprocess.Popen(cmd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    run = tmp_path / "ray" / "paper_2v2" / "mappo" / "seed0"
    try:
        deadline = time.monotonic() + 180
        while not (run / "checkpoint.safetensors").exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        victims = _ray_task_processes("train_cell", p.pid)
        assert victims, "no Ray worker running the training task"
        for v in victims:
            v.kill()  # SIGKILL, as an OOM killer or a lost node would
        out, err = p.communicate(timeout=600)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 0, err[-2000:]
    assert json.loads(out)["failures"] == []
    uninterrupted = train_run(load_scenario("paper_2v2", TINY), "mappo", 0, tmp_path / "direct", episodes=200,
                              progress=False)
    assert json.loads((run / "done.json").read_text())["policy_version"] == uninterrupted["policy_version"]


@pytest.mark.slow
def test_ctrl_c_stops_the_sweep_and_keeps_finished_cells(tmp_path):
    """Ctrl-C keeps the finished cell, and the cell in training stops at a checkpoint of its last
    whole update (no periodic checkpoint here: only the stop writes one), which the same command
    resumes from."""
    from jam_agent.checkpoint import read_metadata

    sets = [a for k, v in {**TINY, "training.checkpoint_every": 10_000}.items() for a in ("--set", f"{k}={v}")]
    cmd = _jam("sweep", "--strategies", "mappo", "--seeds", "0,1", "--episodes", "240", "--workers", "1",
               "--results", str(tmp_path), "--eval-episodes", "2", *sets)
    # as from a terminal: SIGINT at its default even if this test runs with it ignored (a background job)
    p = subprocess.Popen(cmd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    first = tmp_path / "paper_2v2" / "mappo" / "seed0" / "done.json"
    try:
        deadline = time.monotonic() + 300
        while not first.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert first.exists()
        # the second cell is running now: stop it after its first update, not after a fixed sleep (a
        # tiny cell can finish within one on a fast machine)
        curve = tmp_path / "paper_2v2" / "mappo" / "seed1" / "curve.csv"
        while time.monotonic() < deadline and (not curve.exists() or len(curve.read_text().splitlines()) < 2):
            time.sleep(0.05)
        family = psutil.Process(p.pid).children(recursive=True)  # its local Ray: raylet, workers
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err[-2000:]
    assert "interrupted" in err
    assert json.loads(first.read_text())["episodes"] == 240  # the finished cell is intact
    second = tmp_path / "paper_2v2" / "mappo" / "seed1"
    assert not (second / "done.json").exists()
    assert "1 running job(s) stopped" in err and "paper_2v2/mappo/seed1" in err, err[-2000:]
    stopped_at = int(read_metadata(second / "checkpoint.safetensors")["training_episodes"])
    assert 0 < stopped_at < 240, stopped_at
    def alive(q: psutil.Process) -> bool:
        try:
            return q.is_running() and q.status() != psutil.STATUS_ZOMBIE
        except psutil.NoSuchProcess:
            return False

    deadline = time.monotonic() + 30
    while any(alive(q) for q in family) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert not [q for q in family if alive(q)]  # nothing of the sweep's Ray is left running


def test_the_nodes_and_jam_up_never_import_ray():
    code = ("import sys, jam_training.cli, jam_training.live.launcher, jam_training.experiments.sweep, "
            "jam_agent.agent_node, jam_sim.simulator_node; sys.exit(1 if 'ray' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code], env=_env()).returncode == 0


class _FakeRay:
    """Ray's cancel / wait / get as _stop_jobs uses them, over refs whose outcome the test chooses:
    a value, an exception, or None (still running)."""

    def __init__(self, outcomes, interrupt_wait=False):
        self.outcomes, self.interrupt_wait = outcomes, interrupt_wait
        self.cancelled = []  # (ref, force)

    def cancel(self, ref, force=False):
        self.cancelled.append((ref, force))

    def wait(self, refs, num_returns=1, timeout=None):
        if self.interrupt_wait and timeout:  # the second Ctrl-C comes during the grace wait
            raise KeyboardInterrupt
        ready = [r for r in refs if self.outcomes[r] is not None]
        return ready, [r for r in refs if r not in ready]

    def get(self, ref):
        outcome = self.outcomes[ref]
        if isinstance(outcome, BaseException):
            raise outcome
        return outcome


@pytest.mark.parametrize("second_ctrl_c", [False, True])
def test_after_ctrl_c_each_running_job_is_told_apart_finished_stopped_failed_or_killed(second_ctrl_c):
    """Stopped = cancelled as asked (a training run wrote its checkpoint); a job that failed on its own
    meanwhile is a failure, not 'stopped'; what is still running after the grace, or at a second
    Ctrl-C, is force-killed, and nothing is left running either way."""
    from ray.exceptions import TaskCancelledError

    from jam_training.experiments.cluster import Job, _stop_jobs

    outcomes = {"a": {"episodes": 10}, "b": TaskCancelledError(), "c": ValueError("bad"), "d": None}
    ray = _FakeRay(outcomes, interrupt_wait=second_ctrl_c)
    pending = {ref: (i, Job(f"job_{ref}", print, {}), 0.0) for i, ref in enumerate(outcomes)}
    ended, stopped, killed = _stop_jobs(ray, dict(pending))
    assert {(r, False) for r in outcomes} <= set(ray.cancelled)  # every one asked to stop first
    if second_ctrl_c:
        assert (ended, stopped, sorted(killed)) == ([], [], ["job_a", "job_b", "job_c", "job_d"])
        assert {r for r, force in ray.cancelled if force} == set(outcomes)
    else:
        assert [(r.name, r.ok) for r in ended] == [("job_a", True), ("job_c", False)]
        assert "bad" in ended[1].error and stopped == ["job_b"] and killed == ["job_d"]
        assert [r for r, force in ray.cancelled if force] == ["d"]
