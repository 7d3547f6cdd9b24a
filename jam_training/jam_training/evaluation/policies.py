"""Which policy files a strategy acts with, and the controller that acts with them.

A trained strategy (jam_training.strategies) acts through a JammerTeam on checkpoints found under
results/runs (or given); a baseline is a controller of jam_agent.baselines.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Optional, Sequence, Union

from jam_agent.baselines import make_baseline
from jam_agent.checkpoint import CheckpointError, load_policy, read_metadata, recorded_recipe, save_policy
from jam_agent.policies import default_policy_path
from jam_agent.team import JammerTeam, make_actor
from jam_sim.config import ConfigError, ScenarioConfig, project_path

from ..strategies import STRATEGIES, get_strategy

RUNS = Path("results/runs")  # under the checkout (project_path), whatever the current directory


def cell_key(scenario: str, noise: Optional[float] = None) -> str:
    """The directory of a sweep's cell of ``scenario`` at p_m ``noise`` (None: the scenario's own)."""
    return scenario if noise is None else f"{scenario}_pm{float(noise):g}"


def default_runs(strategy: str, scenario: str, recipe: str = "paper", noise: Optional[float] = None) -> Path:
    """Where a sweep saves a trained strategy's runs: results/runs/<scenario>[_pm<noise>]/<strategy
    run>[_<recipe>]/ (absolute, so that a Ray worker started elsewhere finds the same files)."""
    return (project_path(RUNS) / cell_key(scenario, noise) / get_strategy(strategy).dir_name(recipe)).resolve()


def policy_files(policy: Optional[str], strategy: str, scenario: str, seeds: Union[int, Sequence[int]],
                 recipe: str = "paper") -> list[list[Path]]:
    """Per training seed, the checkpoint(s) to act with: one shared file, or one per jammer (IPPO).

    ``policy`` is a file (used for every seed), a run directory (policy.safetensors), or a root
    holding seed*/ run directories; default: default_runs(strategy, scenario, recipe).
    ``seeds``: how many (the runs seed0..seed<n-1>), or which training seeds (their seed<k>/ runs).
    """
    s = get_strategy(strategy)
    root = Path(policy).resolve() if policy else default_runs(strategy, scenario, recipe)
    count = seeds if isinstance(seeds, int) else len(seeds)
    if root.is_file():
        check_made_by([root], strategy)
        if s.trainer == "ippo" and root.name == "policy.safetensors":  # a run's: jammer 0's actor alone
            return [jammer_policy_files(root.parent)] * count  # would act for every jammer
        return [[root]] * count
    runs = run_dirs(root)
    if not runs:
        raise FileNotFoundError(f"no trained '{s.run_name}' policy under {root} (train one with `jam train`)")
    if not isinstance(seeds, int) and runs != [root]:  # exactly these seeds' runs, whichever others exist
        found = {d.name: d for d in runs}
        missing = [f"seed{k}" for k in seeds if f"seed{k}" not in found]
        if missing:
            raise FileNotFoundError(f"no trained '{s.run_name}' run {', '.join(missing)} under {root}"
                                    + _what_evaluates(runs))
        runs = [found[f"seed{k}"] for k in seeds]
    if len(runs) < count and runs == [root]:
        raise FileNotFoundError(f"{count} seeds asked, and {root} is one trained '{s.run_name}' run: evaluate it "
                                f"with --seeds 1, or its policy file on {count} evaluation seed sets with --policy "
                                f"{root / 'policy.safetensors'}")
    if len(runs) < count:
        raise FileNotFoundError(f"{count} seeds asked, {len(runs)} trained '{s.run_name}' run(s) under {root}"
                                + _what_evaluates(runs))
    if isinstance(seeds, int) and runs != [root] and [int(d.name[4:]) for d in runs[:count]] != list(range(count)):
        # a count is seeds 0..n-1, each on its own evaluation set: other runs would pass for them
        raise FileNotFoundError(f"--seeds {count} evaluates the runs seed0..seed{count - 1}, which {root} does not "
                                "hold all of" + _what_evaluates(runs))
    check_made_by([d / "policy.safetensors" for d in runs[:count]], strategy)
    return [jammer_policy_files(d) if s.trainer == "ippo" else [d / "policy.safetensors"] for d in runs[:count]]


def run_dirs(root: Path) -> list[Path]:
    """``root`` itself when it is a run directory (policy.safetensors), else its seed<k>/ runs in
    seed order."""
    if (root / "policy.safetensors").exists():
        return [root]
    seeds = (d for d in root.glob("seed*") if d.name[4:].isdigit() and (d / "policy.safetensors").exists())
    return sorted(seeds, key=lambda d: int(d.name[4:]))


def _what_evaluates(runs: list[Path]) -> str:
    """The end of a refusal of seeds a root of seed*/ runs does not hold: the runs it holds and the
    --seeds that evaluates them (a count takes the first runs found: only for seed0..seed<n-1>)."""
    ids = [int(d.name[4:]) for d in runs]
    # a count means seeds 0..n-1; any other runs take the list form ("3," is the list of seed 3 alone)
    form = str(len(ids)) if ids == list(range(len(ids))) else ",".join(map(str, ids)) + ("," if len(ids) == 1 else "")
    return f" ({', '.join(d.name for d in runs)}): evaluate {'it' if len(ids) == 1 else 'them'} with --seeds {form}"


def first_policy_file(policy: str) -> Path:
    """What ``--policy`` names, as one checkpoint: the file, a run directory's policy.safetensors or
    the first seed*/ run's under a root. CheckpointError when there is none."""
    root = Path(policy)
    if not root.is_dir():
        return root
    runs = run_dirs(root)
    if not runs:
        raise CheckpointError(f"{root}: no policy.safetensors in it, nor in seed<k>/ runs under it")
    return runs[0] / "policy.safetensors"


def check_made_by(files: list[Path], strategy: str) -> None:
    """Refuse policies another training strategy made (their "strategy"): evaluated as ``strategy``
    they would be labelled and acted with as what they are not. Files that name none pass."""
    s = get_strategy(strategy)
    for f in files:
        try:
            made_by = read_metadata(f).get("strategy")
        except CheckpointError:
            continue  # not a jam policy: loading it says why
        if made_by is not None and made_by != s.run_name:
            fits = [n for n, o in STRATEGIES.items() if o.trained and o.run_name == made_by]
            raise ConfigError(f"{f} is a '{made_by}' policy, not a '{s.run_name}' one: evaluate it with "
                              f"{' or '.join(f'--strategy {n}' for n in fits) or 'its own strategy'}, or "
                              f"without --strategy (the strategy and acting mode its file records)")


def jammer_policy_files(run: Path) -> list[Path]:
    """An IPPO run's actors, policy_jammer_<w>.safetensors in jammer order.  Missing ones, or ones saved
    at another point of training than the run's policy.safetensors (a stale copy), are refused: either
    would otherwise evaluate as that run with other actors."""
    files = sorted(run.glob("policy_jammer_*.safetensors"), key=lambda f: int(f.stem.rsplit("_", 1)[1]))
    if not files:
        raise FileNotFoundError(f"{run}: no policy_jammer_<w>.safetensors (an IPPO run has an actor per jammer)")
    trained = read_metadata(run / "policy.safetensors").get("training_episodes")
    saved_at = {f.name: read_metadata(f).get("training_episodes") for f in files}
    stale = [f"{name} ({n})" for name, n in saved_at.items() if n != trained]
    if stale:
        raise CheckpointError(f"{run}: {', '.join(stale)} saved at other training episodes than "
                              f"policy.safetensors ({trained}): stale per-jammer policies")
    return files


def make_controller(strategy: str, cfg: ScenarioConfig, num_envs: int, files: Optional[list[Path]] = None):
    """A controller for ``num_envs`` environments: a JammerTeam on ``files`` (a trained strategy) or
    the baseline."""
    s = get_strategy(strategy)
    if not s.trained:
        return make_baseline(strategy, cfg, num_envs)
    actors = [load_policy(f, cfg, s.observation).actor for f in files]
    return JammerTeam(cfg, actors[0] if len(actors) == 1 else actors, num_envs, deterministic=s.deterministic,
                      observation=s.observation)


def default_strategy_and_policy(policy: Optional[str], cfg: Optional[ScenarioConfig] = None) -> tuple[str, str]:
    """No strategy given: ``policy`` (a file, run directory or root of seed*/ runs; else ``cfg``'s
    shipped default) acted with as its file says - the strategy that trained it and, for MAPPO, the
    mode recorded in the file (as a live agent with action_mode auto acts). ("mappo", "") when no
    policy is given and none is shipped for the scenario: an untrained actor (untrained_policy)."""
    if not policy:
        shipped = default_policy_path(cfg.name if cfg is not None else "paper_2v2")
        if shipped is None:
            return "mappo", ""
        policy = str(shipped)
    try:
        meta = read_metadata(first_policy_file(policy))
    except CheckpointError as err:
        raise ConfigError(str(err)) from None
    made_by = meta.get("strategy", "mappo")
    if made_by not in STRATEGIES or not STRATEGIES[made_by].trainable:
        raise ConfigError(f"{policy}: made by strategy '{made_by}', which jam eval does not know; give --strategy")
    if made_by != "mappo":
        return made_by, policy
    return ("mappo_det" if meta.get("acting_mode") == "deterministic" else "mappo"), policy


def untrained_policy(cfg: ScenarioConfig, directory: Path, policy_seed: int = 0) -> Path:
    """The untrained seeded actor an agent acts with when it has no policy (policy seed 0: the
    agent node's), as a policy file in ``directory``, so that it is evaluated as the agents run it."""
    path = Path(directory) / f"untrained_{cfg.name}_seed{policy_seed}.safetensors"
    save_policy(path, make_actor(cfg, policy_seed), cfg, extra_metadata={"strategy": "mappo"})
    return path


def eval_policy(cfg: ScenarioConfig, strategy: Optional[str], policy: Optional[str], noise: Optional[float],
                own_noise: float, scratch: Path) -> tuple[str, Optional[str], bool]:
    """`jam eval`'s strategy, policy argument, and whether that is the untrained actor (saved in
    ``scratch``; no default is shipped for the scenario). No strategy: default_strategy_and_policy.
    A trained strategy without a policy at ``noise`` other than the scenario's ``own_noise``: the
    sweep's runs trained at it."""
    if strategy is None:
        strategy, policy = default_strategy_and_policy(policy, cfg)
        if not policy:
            return strategy, str(untrained_policy(cfg, scratch)), True
        return strategy, policy, False
    if policy is None and noise is not None and get_strategy(strategy).trained:  # the sweep's cell at p_m, or the scenario's own
        at_noise = default_runs(strategy, cfg.name, cfg.training.recipe, noise)
        if at_noise.exists() or noise != own_noise:
            policy = str(at_noise)
    return strategy, policy, False


def check_recipe(files: Sequence[Path], recipe: Optional[str]) -> None:
    """Refuse an explicit --recipe ``recipe`` that contradicts a policy file's own (ConfigError naming
    both): the file's belief encoding, filter process noise and architecture act whatever the recipe,
    or - in a file that records no filter process noise - the recipe's would, which the policy was not
    trained with; either way the result would be labelled with a recipe that did not train it."""
    if not recipe:
        return
    for f in files:
        try:
            meta = read_metadata(f)
        except CheckpointError:
            continue  # not a jam policy: loading it says why
        own = recorded_recipe(meta)
        if own != recipe:
            how = "" if meta.get("recipe") else " (it records none: the paper recipe's, from before recipes were recorded)"
            raise ConfigError(f"--recipe {recipe} contradicts {f}, a policy trained with the '{own}' recipe{how}: "
                              f"jam eval evaluates a policy under the recipe that trained it; drop --recipe "
                              f"(or give --recipe {own}), or evaluate a '{recipe}' policy (--policy, or --strategy "
                              f"<strategy> --recipe {recipe} without --policy: the sweep's runs)")


def training_record(f: Path) -> dict:
    """What trained the policy file ``f``, as far as it is recorded: {"episodes": n, "seed": k}, None
    for what is not known. From the done.json of the run that exported it (beside ``f``, or beside the
    run's file it was shipped from), when that run's policy has ``f``'s weights or ``f`` is one of its
    per-jammer actors; else from ``f``'s metadata: training_episodes (0 there is what save_policy
    records when given none: unknown) and seed (a training checkpoint's)."""
    try:
        meta = read_metadata(f)
    except CheckpointError:
        return {"episodes": None, "seed": None}
    done = _run_record(Path(f), meta)
    source = done if done is not None else {"episodes": meta.get("training_episodes"), "seed": meta.get("seed")}
    episodes, seed = _int_or_none(source.get("episodes")), _int_or_none(source.get("seed"))
    return {"episodes": episodes if episodes or done is not None else None, "seed": seed}


def _run_record(f: Path, meta: dict[str, str]) -> Optional[dict]:
    """The done.json of the `jam train` run ``f`` (metadata ``meta``) is the policy of; None if none is found."""
    places = [f.parent] + ([project_path(meta["shipped_from"]).parent] if meta.get("shipped_from") else [])
    for run in places:
        try:
            done = json.loads((run / "done.json").read_text())
        except (OSError, ValueError):
            continue
        if not isinstance(done, dict) or not done.get("policy_version"):
            continue
        if done["policy_version"] == meta.get("version"):
            return done
        if run != f.parent or not f.name.startswith("policy_jammer_"):  # another file copied in is not its
            continue
        try:  # one of the run's per-jammer actors (IPPO), saved with its policy.safetensors
            same_run = read_metadata(run / str(done.get("policy", "policy.safetensors"))).get(
                "version") == done["policy_version"] and meta.get("training_episodes") == str(done.get("episodes"))
        except CheckpointError:
            same_run = False
        if same_run:
            return done
    return None


def _int_or_none(value) -> Optional[int]:
    try:
        return int(value)
    except (TypeError, ValueError):
        return None


def training_warnings(cfg: ScenarioConfig, files: Sequence[Path]) -> list[str]:
    """One line per policy file used where ``cfg`` differs from its training scenario (fields that
    change what the actor sees or the world's motion): each field, its trained value and its value now."""
    from jam_agent.checkpoint import training_mismatches

    lines, seen = [], set()
    for f in files:
        if f in seen:
            continue
        seen.add(f)
        try:
            found = training_mismatches(read_metadata(f), cfg, f)
        except CheckpointError:
            continue  # not a jam policy: loading it says why
        if found:
            lines.append(f"{f} is used outside what it was trained on: " + "; ".join(str(m) for m in found))
    return lines
