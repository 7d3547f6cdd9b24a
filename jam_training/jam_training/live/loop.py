"""`jam loop`: the live record-train-swap loop.

The agents stay up the whole time. Each iteration runs K lockstep episodes through the live
system with a fresh recorder, reads the finalized bag back into a rollout batch, makes one PPO
update (centralized critic), writes the new actor and hot-swaps it into the running agents.
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable, Optional

from jam_sim.config import ScenarioConfig

from ..data.dataset import read_rollouts
from ..data.offline import initial_learner
from ..learning.train import save_learner, train_on_batch
from .launcher import System, system_plan
from .swap import swap_policy


class LoopError(RuntimeError):
    """The loop cannot go on: a node exited, no complete episode was recorded, or a swap was refused."""


def iteration_line(row: dict) -> str:
    """One iteration of the loop in a line (the progress of `jam loop`)."""
    return (f"iteration {row['iteration']}: leader {row['leader_jammed_pct']:.1f} %  follower "
            f"{row['follower_jammed_pct']:.1f} %  all {row['all_jammed_pct']:.1f} %  reward "
            f"{row['mean_episode_reward']:.1f}  [{row['dataset']}; missed {row['missed_commands']}; "
            f"acted {row['acted_with']} -> swapped in {row['new_version']}; {row['iteration_s']:.1f} s]")


def loop_table(rows: list[dict]) -> dict:
    """Jamming per iteration, `jam loop`'s closing table."""
    return {f"iteration {r['iteration']}": f"all {r['all_jammed_pct']:.1f} %, reward {r['mean_episode_reward']:.1f}"
            for r in rows}


def run_loop(cfg: ScenarioConfig, scenario: str, overrides: list[str], seed: int, iterations: int,
             episodes_per_iteration: int, out_dir, policy: Optional[str] = None,
             report: Callable[[dict], None] = lambda row: None, env: Optional[dict] = None) -> list[dict]:
    out = Path(out_dir)
    (out / "policies").mkdir(parents=True, exist_ok=True)
    learner = initial_learner(cfg, policy, seed)
    started_at = learner.episodes  # the schedules count from the policy the loop goes on from
    start_policy = out / "policies" / "iter_000.safetensors"
    save_learner(start_policy, learner, cfg, "mappo", "belief", seed)
    agents = [s for s in system_plan(cfg, scenario, overrides, seed, 0, str(start_policy.resolve()),
                                     run_dir=str(out / "agents")) if s.executable == "agent"]
    system = System(agents, out / "logs", env)
    rows: list[dict] = []
    try:
        system.start_agents()
        for k in range(iterations):
            t0 = time.perf_counter()
            it_dir = out / f"iter_{k + 1:03d}"
            bag = it_dir / "bag"
            plan = system_plan(cfg, scenario, overrides, seed, episodes_per_iteration, record=str(bag.resolve()),
                               run_dir=str(it_dir), first_episode=k * episodes_per_iteration)
            run = System([s for s in plan if s.executable != "agent"], it_dir / "logs", env)
            try:
                run.start_before_simulator(cfg.num_jammers)  # the recorder, matched with the running agents
                sim = run.start(next(s for s in plan if s.executable == "simulator"))
                while sim.poll() is None:
                    dead = [key for key, p in system.procs.items() if p.poll() is not None]
                    if dead:
                        raise LoopError(f"{', '.join(dead)} exited; see {out / 'logs'}")
                    time.sleep(0.05)
            finally:
                run.stop_all()  # simulator (done), then the recorder finalizes the bag
            t_live = time.perf_counter() - t0
            sim_summary = json.loads((it_dir / "simulator.json").read_text())
            batch, rep = read_rollouts([bag], cfg, learner.actors[0].input_dim,
                                       states=learner.critic_kind != "beliefs")
            if batch.num_episodes == 0:
                raise LoopError(f"iteration {k + 1}: no complete episode in {bag} ({rep.line()})")
            stats = train_on_batch(learner, batch, cfg, seed, started_at)
            new_policy = out / "policies" / f"iter_{k + 1:03d}.safetensors"
            version = save_learner(new_policy, learner, cfg, "mappo", "belief", seed)
            swapped = swap_policy(str(new_policy), [f"/jammer_{w}/agent" for w in range(cfg.num_jammers)])
            if not all(r["success"] for r in swapped.values()):
                raise LoopError(f"hot swap refused: {swapped}")
            m = batch.metrics()
            row = {"iteration": k + 1, "episodes": batch.num_episodes, "dataset": rep.line(),
                   "leader_jammed_pct": m["leader_jammed_pct"], "follower_jammed_pct": m["follower_jammed_pct"],
                   "all_jammed_pct": m["all_jammed_pct"], "mean_episode_reward": m["mean_episode_reward"],
                   "missed_commands": sim_summary.get("missed_commands"), "acted_with": batch.versions[0],
                   "new_version": version, "value_loss": stats["value_loss"], "approx_kl": stats["approx_kl"],
                   "surrogate_gain": stats["surrogate_gain"], "explained_variance": stats["explained_variance"],
                   "live_s": round(t_live, 2), "iteration_s": round(time.perf_counter() - t0, 2), "bag": str(bag)}
            rows.append(row)
            report(row)
    finally:
        system.stop_all()
    (out / "loop.json").write_text(json.dumps(rows, indent=1))
    return rows


