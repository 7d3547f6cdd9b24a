"""Where a learned policy and a rule differ: all-jammed % by situation, on the same evaluation episodes.

Adversaries ignore the beams, so the policy and the rule see the same world, step for step, on an
evaluation seed set; the difference in all-jammed can then be split by what the situation was:

- by fit: the narrowest span of all adversaries' true bearings over the jammers, in beam widths (below
  1, one jammer's beam can cover them all);
- by belief width: the team's mean particle-filter std (the rule's own filters), in quartiles.

    python scripts/by_situation.py paper_2v4 --noise 0.05 --runs results/runs/paper_2v4_pm0.05/mappo_best
"""
import numpy as np

from jam_sim.angles import wrap
from jam_sim.config import load_scenario
from jam_sim.world import BatchedWorld
from jam_training.evaluation.evaluate import evaluation_seed
from jam_training.evaluation.policies import make_controller
from run_measures import measure_or_exit, parser, save_json

FIT_EDGES = (0.9, 1.5, 2.5)  # beam widths: all fit in one beam (with the rule's 10 % margin), nearly, far apart


class RecordingFilters:
    """A controller's particle filters, unchanged, keeping each step's mean belief std per owner: the
    circular std sqrt(-2 ln R), in rad, of the circular variance 1 - R the filter returns."""

    def __init__(self, filters):
        self.filters, self.stds = filters, []

    def __getattr__(self, name):
        return getattr(self.filters, name)

    def step(self, bearings):
        mean, var = self.filters.step(bearings)
        resultant = 1.0 - np.clip(var, 0.0, 1.0 - 1e-12)  # 1 - V is -eps off 1 when all particles agree
        self.stds.append(np.sqrt(-2.0 * np.log(resultant)).mean(axis=-1))
        return mean, var


def run(cfg, controller, seeds, record_beliefs: bool = False) -> dict:
    """Step the world as jam_agent.episodes.run_episode_batch does; per step (T, E): all jammed, the
    narrowest span over the jammers (beam widths) and, with ``record_beliefs``, the controller's mean
    belief std (rad; a controller with a ``filters`` attribute, as the rules have)."""
    world = BatchedWorld(cfg, len(seeds))
    bearings = world.reset(seeds)
    controller.reset(seeds)
    if record_beliefs:
        controller.filters = RecordingFilters(controller.filters)
    all_jammed, jammed, span, true_bearings = [], [], [], []
    for _ in range(cfg.world.episode_steps):
        true = world.true_bearings()  # (E, W, M) where the adversaries are when the beams are set
        rel = wrap(true - true[..., :1])
        span.append((rel.max(-1) - rel.min(-1)).min(-1) / (2 * cfg.beam.half_width))
        true_bearings.append(true)
        res = world.step(controller.decide(bearings, world.beams.copy(), world).actions)
        bearings = res.bearings
        all_jammed.append(res.jammed_any.all(-1))
        jammed.append(res.jammed)
    out = {"all_jammed": np.array(all_jammed), "jammed": np.array(jammed), "span": np.array(span),
           "true": np.array(true_bearings)}
    if record_beliefs:
        stds = controller.filters.stds
        out["belief_std"] = np.array(stds).reshape(len(stds), len(seeds), -1).mean(-1)
    return out


def assignment(jammed) -> dict:
    """Who covers whom, from jammed (T, E, W, M): % of steps jammer w's beam covers adversary m; the
    adversary each jammer holds (the one it covers most: w mod M for the rules, any convention for a
    policy); and % of steps it covers two or more adversaries without the one it holds."""
    jammed = np.asarray(jammed, bool)
    covers = jammed.mean(axis=(0, 1))  # (W, M)
    held = covers.argmax(-1)
    holds = jammed[..., np.arange(jammed.shape[-2]), held]  # (T, E, W)
    return {"covers_pct": (100 * covers).round(1).tolist(), "holds": held.tolist(),
            "two_or_more_without_held_pct": (100 * ((jammed.sum(-1) >= 2) & ~holds).mean(axis=(0, 1))).round(1).tolist()}


def by_bins(values, edges, rule, policy) -> list[dict]:
    """All-jammed % of rule and policy for the steps in each bin of ``values`` (edges ascending)."""
    values, rule, policy = (np.asarray(x).reshape(-1) for x in (values, rule, policy))
    bins = np.digitize(values, edges)
    lows, highs = (-np.inf, *edges), (*edges, np.inf)
    rows = []
    for i, (lo, hi) in enumerate(zip(lows, highs)):
        m = bins == i
        n = int(m.sum())
        r, p = (100 * float(x[m].mean()) if n else float("nan") for x in (rule, policy))
        rows.append({"low": lo, "high": hi, "steps_pct": 100 * n / values.size, "rule": r, "policy": p,
                     "difference": p - r})
    return rows


def compare(scenario: str, noise, policies: dict, rule: str, episodes: int) -> dict:
    """Each training seed k's policy (``policies``: {k: best-recipe policy file}) against ``rule`` on
    evaluation seed set k, as `jam eval` pairs them."""
    over = {} if noise is None else {"sensing.bearing_noise_std": noise}
    cfg_rule, cfg_policy = load_scenario(scenario, over), load_scenario(scenario, over, recipe="best")
    runs = []
    for k, policy in policies.items():
        seeds = [evaluation_seed(k, e) for e in range(episodes)]
        r = run(cfg_rule, make_controller(rule, cfg_rule, episodes), seeds, record_beliefs=True)
        p = run(cfg_policy, make_controller("mappo_det", cfg_policy, episodes, [policy]), seeds)
        if not np.array_equal(r["true"], p["true"]):
            raise RuntimeError("the policy's and the rule's worlds differ: the comparison is not paired")
        runs.append((r, p))
    def joined(key: str, of: int) -> np.ndarray:  # of 0: the rule's runs, 1: the policy's; episodes side by side
        return np.concatenate([pair[of][key] for pair in runs], axis=1)

    span, rule_jammed, policy_jammed = joined("span", 0), joined("all_jammed", 0), joined("all_jammed", 1)
    std_deg = np.degrees(joined("belief_std", 0))
    quartiles = tuple(float(q) for q in np.quantile(std_deg, (0.25, 0.5, 0.75)))
    return {"scenario": scenario, "bearing_noise_std": cfg_rule.sensing.bearing_noise_std, "rule": rule,
            "policies": {k: str(p) for k, p in policies.items()}, "episodes_per_seed": episodes,
            "all_jammed": {"rule": 100 * float(rule_jammed.mean()), "policy": 100 * float(policy_jammed.mean())},
            "by_fit": by_bins(span, FIT_EDGES, rule_jammed, policy_jammed),
            "by_belief_std_deg": by_bins(std_deg, quartiles, rule_jammed, policy_jammed),
            "assignment": {k: {"rule": assignment(r["jammed"]), "policy": assignment(p["jammed"])}
                           for k, (r, p) in zip(policies, runs)}}


def table(rows, unit: str) -> str:
    lines = [f"| {unit} | steps % | rule | policy | policy - rule |", "|---|---|---|---|---|"]
    for r in rows:
        lo, hi = ("" if np.isinf(r["low"]) else f"{r['low']:.2f}"), ("" if np.isinf(r["high"]) else f"{r['high']:.2f}")
        lines.append(f"| {lo} - {hi} | {r['steps_pct']:.1f} | {r['rule']:.1f} | {r['policy']:.1f} | "
                     f"{r['difference']:+.1f} |")
    return "\n".join(lines)


def main() -> None:
    p = parser(__doc__.splitlines()[0], episodes=100)
    p.add_argument("--rule", default="heuristic_unowned")
    a = p.parse_args()
    policies, result = measure_or_exit("by_situation", compare, a, a.rule, a.episodes)
    print(f"{a.scenario}, p_m {result['bearing_noise_std']}: {len(policies)} seeds x {a.episodes} episodes; "
          f"all jammed: {a.rule} {result['all_jammed']['rule']:.1f}, policy (deterministic) "
          f"{result['all_jammed']['policy']:.1f}")
    print(table(result["by_fit"], "narrowest span (beam widths)"))
    print(table(result["by_belief_std_deg"], "mean belief std (deg)"))
    print("who covers whom: % of steps jammer w covers adversary m (the one it holds in []), and two or more "
          "without the one it holds")
    for k, both in result["assignment"].items():
        for name, cover in both.items():
            print(f"  seed {k} {name:6s} " + "; ".join(
                f"jammer {w}: " + " ".join(f"[{x:4.1f}]" if m == cover["holds"][w] else f" {x:4.1f} "
                                           for m, x in enumerate(row))
                + f" | 2+ without {cover['two_or_more_without_held_pct'][w]:4.1f}"
                for w, row in enumerate(cover["covers_pct"])))
    save_json(a.json, result)


if __name__ == "__main__":
    main()
