"""Benchmarks behind `jam bench ...`: figures measured here, never typed by hand."""
from __future__ import annotations

import contextlib
import json
import os
import random
import resource
import shutil
import tempfile
import time
from pathlib import Path
from typing import Optional, Sequence

import numba
import numpy as np

from jam_agent.particle_filter import BatchedParticleFilter
from jam_agent.team import JammerTeam, make_actor
from jam_sim.config import ScenarioConfig
from jam_sim.world import BatchedWorld


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def particle_steps_per_s(cfg: ScenarioConfig, owners: int = 256, steps: int = 20, repeats: int = 5) -> list[float]:
    """Filter throughput on one core, (owners x M filters x N particles) per second, per repetition."""
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        pf = BatchedParticleFilter(owners, cfg.num_adversaries, cfg.filter, cfg.sensing.bearing_noise_std)
        pf.reset(np.arange(owners, dtype=np.uint64))
        obs = np.random.default_rng(0).uniform(-np.pi, np.pi, (steps + 1, owners, cfg.num_adversaries))
        pf.step(obs[0])  # compile / warm up
        rates = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for t in range(steps):
                pf.step(obs[t + 1])
            rates.append(owners * cfg.num_adversaries * cfg.filter.num_particles * steps / (time.perf_counter() - t0))
    finally:
        numba.set_num_threads(threads)
    return rates


def env_steps_per_s(cfg: ScenarioConfig, num_envs: int, steps: int = 100, parallel: bool = True) -> float:
    """World + every jammer's filters + actor forward, E environments stepped together."""
    world = BatchedWorld(cfg, num_envs)
    team = JammerTeam(cfg, make_actor(cfg, 0), num_envs, parallel_filters=parallel)
    seeds = np.arange(num_envs)
    bearings = world.reset(seeds)
    team.reset(seeds)
    for _ in range(3):  # warm up
        bearings = world.step(team.decide(bearings, world.beams).actions).bearings
    t0 = time.perf_counter()
    for _ in range(steps):
        bearings = world.step(team.decide(bearings, world.beams).actions).bearings
    return num_envs * steps / (time.perf_counter() - t0)


def bench_core(cfg: ScenarioConfig, sizes=(1, 64, 256), quick: bool = False) -> dict:
    runs = particle_steps_per_s(cfg, steps=5 if quick else 20, repeats=1 if quick else 5)
    env = {str(E): env_steps_per_s(cfg, E, steps=20 if quick else (400 if E == 1 else 100)) for E in sizes}
    return {
        "scenario": cfg.name,
        "particles": cfg.filter.num_particles,
        "jammers": cfg.num_jammers,
        "adversaries": cfg.num_adversaries,
        "numba_threads": numba.get_num_threads(),
        "particle_steps_per_s": float(np.median(runs)),  # median of the repetitions
        "particle_steps_per_s_runs": [round(r) for r in runs],
        "env_steps_per_s": env,
        "peak_rss_mb": _peak_rss_mb(),
    }


@contextlib.contextmanager
def own_ros_domain():
    """A ROS domain of the benchmark's own (JAM_BENCH_DOMAIN_ID or a random one), restored after."""
    from ..live.launcher import on_domain

    with on_domain(os.environ.get("JAM_BENCH_DOMAIN_ID", str(random.randint(110, 160)))):
        yield dict(os.environ)


def bench_ros(cfg: ScenarioConfig, scenario: str, overrides: Sequence[str] = (), episodes: int = 3, seed: int = 0,
              runs: int = 1) -> dict:
    """The live system in lockstep with the recorder on, started ``runs`` times: the run of median
    throughput (one run on this 2-core machine varies by +-15 % from one minute to the next), every
    run's throughput, the worst p99 of any run, and the messages lost in all of them.  ``overrides``:
    the FIELD=VALUE items the nodes get, those ``cfg`` was built with."""
    return summarize_ros_runs([_bench_ros_once(cfg, scenario, list(overrides), episodes, seed)
                               for _ in range(max(1, int(runs)))])


def summarize_ros_runs(results: list[dict]) -> dict:
    """The median-throughput run of several, with what every run adds to it (see bench_ros)."""
    rates = [r["lockstep_steps_per_s"] or 0.0 for r in results]
    median = results[sorted(range(len(rates)), key=rates.__getitem__)[len(rates) // 2]]
    return median | {
        "runs": len(results), "lockstep_steps_per_s_runs": rates,
        "decision_p99_ms_worst_run": {agent: max(r["decision_latency_ms"][agent]["p99"] for r in results)
                                      for agent in median["decision_latency_ms"]},
        "messages_lost": sum(r["messages_lost"] for r in results),
        "missed_commands": sum(r["missed_commands"] for r in results)}


def _node_name(cmdline: list[str]) -> Optional[str]:
    """'simulator', 'recorder', 'jammer_0/agent', ... (namespace / node name, else the executable's)
    for a node process started from the workspace."""
    exe = next((arg for arg in cmdline if "/lib/jam_" in arg), None)
    if exe is None:
        return None
    remapped = {arg.split(":=", 1)[0]: arg.split(":=", 1)[1].strip("/") for arg in cmdline
                if arg.startswith(("__ns:=", "__node:="))}
    return "/".join(p for p in (remapped.get("__ns", ""), remapped.get("__node", Path(exe).name)) if p)


class NodeCpuSampler:
    """CPU seconds (user + system, all threads) of every node process below this one, sampled every
    ``period`` seconds on time.monotonic() (one clock for all processes on Linux) in a thread."""

    def __init__(self, period: float = 0.05):
        import threading

        self.period, self.samples = period, []  # [(t, {(node, pid): cpu_s})]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="cpu-sampler", daemon=True)

    def _run(self) -> None:
        import psutil

        me, procs, unnamed, scanned = psutil.Process(), {}, {}, -1.0
        while not self._stop.wait(self.period):
            if time.monotonic() - scanned >= 1.0:  # children() reads all of /proc: once a second
                scanned = time.monotonic()
                with contextlib.suppress(psutil.Error):
                    unnamed.update({c.pid: c for c in me.children(recursive=True) if c.pid not in procs})
            for pid, child in list(unnamed.items()):  # named once it runs its node (not between fork and exec)
                with contextlib.suppress(psutil.Error):
                    if (name := _node_name(child.cmdline())) is not None:
                        procs[pid] = (child, name)
                        del unnamed[pid]
            now, cpu = time.monotonic(), {}
            for pid, (child, name) in list(procs.items()):
                with contextlib.suppress(psutil.Error):  # gone: no sample
                    times = child.cpu_times()
                    cpu[(name, pid)] = times.user + times.system
            self.samples.append((now, cpu))

    def __enter__(self) -> "NodeCpuSampler":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def cpu_ms_per_step(samples: list[tuple[float, dict]], start: float, end: float, steps: int) -> dict:
    """Each node's CPU milliseconds per step between ``start`` and ``end`` (its samples linearly
    interpolated at both), and the cores they kept busy together: {} unless samples bracket both.
    Samples are keyed (node, pid): a node that ran as more than one process meanwhile (restarted)
    has no figure rather than a wrong one."""
    def at(t: float, key: tuple) -> Optional[float]:
        points = [(ts, cpu[key]) for ts, cpu in samples if key in cpu]
        for (t0, c0), (t1, c1) in zip(points, points[1:]):
            if t0 <= t <= t1:
                return c0 + (c1 - c0) * (t - t0) / (t1 - t0) if t1 > t0 else c0
        return None

    pids: dict[str, list[tuple]] = {}  # node -> its processes sampled within the window
    for key in sorted({key for ts, cpu in samples if start <= ts <= end for key in cpu}):
        pids.setdefault(key[0], []).append(key)
    used = {name: (b - a) for name, (key, *others) in pids.items()
            if not others and (a := at(start, key)) is not None and (b := at(end, key)) is not None}
    if not used or steps <= 0 or end <= start:
        return {}
    return {"cpu_ms_per_step": {name: 1000 * c / steps for name, c in used.items()},
            "cpu_ms_per_step_total": 1000 * sum(used.values()) / steps,
            "busy_cores": sum(used.values()) / (end - start)}


def _bench_ros_once(cfg: ScenarioConfig, scenario: str, overrides: list[str], episodes: int, seed: int) -> dict:
    from jam_contract import topics

    from jam_bag import bag_info

    from ..live.launcher import ScratchRunDir, run_up

    with ScratchRunDir("jam_bench_ros_") as run_dir:
        bag = run_dir.path / "bag"
        with own_ros_domain(), NodeCpuSampler() as sampler:
            r = run_up(cfg, scenario, overrides, seed, episodes, "", str(bag), "lockstep", 10.0, "auto",
                       str(run_dir.path))
        run_dir.keep = True  # until the bag is read: a bag that cannot be read is worth keeping
        steps = episodes * cfg.world.episode_steps
        expected = {topics.JAM_STATUS: steps, topics.GROUND_TRUTH: steps, topics.EPISODE: 2 * episodes}
        for w in range(cfg.num_jammers):
            for name in (topics.BEARINGS, topics.BEAM_COMMAND, topics.DECISION, topics.BEAM_STATE):
                expected[topics.jammer_topic(w, name)] = steps
        recorded = {t: v["count"] for t, v in bag_info(bag)["topics"].items()}
        lost = {t: n - recorded.get(t, 0) for t, n in expected.items() if recorded.get(t, 0) != n}
        missed = int(sum(r.get("missed_commands", [])))
        messages_lost = int(sum(max(v, 0) for v in lost.values())) + missed
        run_dir.keep = bool(messages_lost)  # a clean run's bag and logs are not what the benchmark is for
    return {
        "scenario": cfg.name, "episodes": episodes, "steps": steps, "particles": cfg.filter.num_particles,
        "lockstep_steps_per_s": r.get("steps_per_s"),
        "decision_latency_ms": {a["agent"]: {"p50": a["latency_ms"]["p50"], "p99": a["latency_ms"]["p99"]}
                                for a in r.get("agents", [])},
        "messages_lost": messages_lost,
        "lost_by_topic": lost, "missed_commands": missed, "bag_messages": sum(recorded.values()),
        "kept_run_dir": str(run_dir.path) if messages_lost else None,  # bag and node logs, to see what was lost
        # while stepping: what each node costs, and how much of the machine they use (the cores it has)
        **cpu_ms_per_step(sampler.samples, *r.get("stepping_monotonic_s", (0.0, 0.0)), steps),
        "cores": os.cpu_count(),
    }


def _collect_seconds(cfg: ScenarioConfig, episodes: int, parallel: bool = False) -> float:
    """Collection alone: the first ``episodes`` training episodes of seed 0, in the recipe's batches,
    with its untrained actor (the same episodes the training benchmark runs)."""
    from ..learning.rollouts import collect
    from ..learning.train import new_learner, training_seed

    actor = new_learner(cfg, "mappo", 0).acting()
    n = cfg.training.episodes_per_update
    t0 = time.perf_counter()
    for start in range(0, episodes, n):
        ids = np.arange(start, min(start + n, episodes))
        collect(cfg, JammerTeam(cfg, actor, len(ids), parallel_filters=parallel), [training_seed(0, int(k)) for k in ids],
                episode_ids=ids)
    return time.perf_counter() - t0


def summarize_paired_runs(best_seconds: list[float], collect_seconds: list[float]) -> dict:
    """The pair (training, collection alone) of median ratio, and every pair's ratio: each pair is
    measured back to back, so the ratio cancels the machine's drift that single timings carry."""
    ratios = [b / c for b, c in zip(best_seconds, collect_seconds)]
    k = sorted(range(len(ratios)), key=ratios.__getitem__)[len(ratios) // 2]
    return {"best_seconds_per_100_episodes": best_seconds[k], "collect_seconds_per_100_episodes": collect_seconds[k],
            "best_over_collect": ratios[k], "best_over_collect_runs": ratios, "best_runs": len(ratios)}


def bench_train(cfg: ScenarioConfig, scenario: str, overrides: Sequence[str] = (), loop_episodes: int = 10,
                best_runs: int = 3) -> dict:
    """Paper-scale training speed (fast collector + updates) and one live-loop iteration (its nodes
    given ``overrides``, as for bench_ros). The best recipe and collection alone are measured
    ``best_runs`` times, in pairs (see summarize_paired_runs)."""
    with tempfile.TemporaryDirectory(prefix="jam_bench_train_") as tmp:  # its runs are removed after
        return _bench_train_in(cfg, scenario, overrides, loop_episodes, best_runs, Path(tmp))


def _bench_train_in(cfg: ScenarioConfig, scenario: str, overrides: Sequence[str], loop_episodes: int,
                    best_runs: int, tmp: Path) -> dict:
    import csv

    from jam_sim.config import load_scenario, parse_overrides

    from ..learning.train import train_run
    from ..live.loop import run_loop

    threads = min(2, os.cpu_count() or 1)  # the best recipe alone on the machine (jam train --threads)

    def seconds_per_100(c: ScenarioConfig, name: str, num_threads: int = 1) -> float:
        train_run(c, "mappo", 0, tmp / f"warm_{name}", episodes=c.training.episodes_per_update, progress=False,
                  num_threads=num_threads)
        shutil.rmtree(tmp / name, ignore_errors=True)  # measured afresh, not resumed
        train_run(c, "mappo", 0, tmp / name, episodes=100, progress=False, num_threads=num_threads)
        with (tmp / name / "curve.csv").open() as f:
            return float(list(csv.DictReader(f))[-1]["seconds"])

    # each recipe under the scenario and --set (a recipe layered over a built configuration would
    # leave the fields it does not name as the other recipe set them)
    paper, best = (load_scenario(scenario, parse_overrides(overrides), recipe=r) for r in ("paper", "best"))
    seconds = seconds_per_100(paper, "paper")
    pairs = [(seconds_per_100(best, "best", threads), _collect_seconds(best, 100, parallel=threads > 1))
             for _ in range(max(1, int(best_runs)))]
    best_summary = summarize_paired_runs([b for b, _ in pairs], [c for _, c in pairs])
    best_seconds = best_summary["best_seconds_per_100_episodes"]
    with own_ros_domain() as env:
        rows = run_loop(cfg, scenario, list(overrides), 0, 2, loop_episodes, tmp / "loop", None, env=env)
    return {"scenario": cfg.name, "seconds_per_100_episodes": seconds,
            "paper_scale_minutes": seconds * cfg.training.episodes / 100 / 60,
            **best_summary, "best_paper_scale_minutes": best_seconds * best.training.episodes / 100 / 60,
            "best_threads": threads,
            "loop_iteration_s": max(r["iteration_s"] for r in rows),
            "loop_iterations": [{k: r[k] for k in ("iteration", "episodes", "live_s", "iteration_s")} for r in rows],
            "loop_episodes_per_iteration": loop_episodes}


def bench_sweep(scenario: str = "paper_2v2", episodes: int = 200) -> dict:
    """Wall time of one 4-cell sweep (best recipe, 4 seeds) with 1 worker and with 2, on one local
    Ray started once (its start-up is not in either time); speedup = t1 / t2."""
    with tempfile.TemporaryDirectory(prefix="jam_bench_sweep_") as tmp:  # its runs are removed after, as train's
        return _bench_sweep_in(Path(tmp), scenario, episodes)


def _bench_sweep_in(tmp: Path, scenario: str, episodes: int) -> dict:
    from .cluster import Cluster
    from .sweep import run_sweep

    kw = dict(scenarios=[scenario], noises=[None], strategies=["mappo"], seeds=[0, 1, 2, 3], episodes=episodes,
              eval_episodes=2, recipe="best", log=lambda s: None, progress=False)
    with Cluster(num_cpus=2):
        run_sweep(**{**kw, "seeds": [0, 1], "episodes": 20}, workers=2, root=tmp / "warm")  # workers import torch
        t0 = time.perf_counter()
        one = run_sweep(**kw, workers=1, root=tmp / "one")
        t1 = time.perf_counter()
        two = run_sweep(**kw, workers=2, root=tmp / "two")
        t2 = time.perf_counter()

    def version(root: Path, job: str) -> str:
        return json.loads((root / job / "done.json").read_text())["policy_version"]

    same = all(version(tmp / "one", r["job"]) == version(tmp / "two", r["job"]) for r in one.runs)
    return {"scenario": scenario, "cells": 4, "episodes_per_cell": episodes, "recipe": "best",
            "one_worker_s": t1 - t0, "two_workers_s": t2 - t1, "speedup": (t1 - t0) / (t2 - t1),
            "identical_results": bool(same and one.trained == two.trained == 4)}


def run_benchmark(target: str, cfg: ScenarioConfig, scenario: str, overrides: Sequence[str], quick: bool,
                  set_given: bool = False, recipe_given: bool = False) -> dict:
    """`jam bench core | ros | train | sweep` (env: marl.bench); ConfigError for an option that the
    target's fixed workload does not take."""
    from jam_sim.config import ConfigError

    if target == "core":
        return bench_core(cfg, quick=quick)
    if target == "sweep":
        if set_given or recipe_given:
            raise ConfigError("jam bench sweep times a fixed grid (best recipe, 4 seeds): --set and --recipe do not "
                              "apply; --scenario does")
        return bench_sweep(scenario, episodes=40 if quick else 200)
    if target == "ros":
        return bench_ros(cfg, scenario, overrides, episodes=1 if quick else 3, runs=1 if quick else 3)
    if recipe_given:
        raise ConfigError("jam bench train times both recipes, paper and best: --recipe does not apply")
    return bench_train(cfg, scenario, overrides, loop_episodes=2 if quick else 10, best_runs=1 if quick else 3)
