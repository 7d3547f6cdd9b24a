"""`jam ship`: make a policy the shipped default of its scenario.

Each scenario has its own default, jam_agent/jam_agent/policies/default_<scenario name>.safetensors,
written into the repository's source tree (what git tracks; scripts/setup.sh's colcon build installs it
for the nodes and `jam`). A policy is shipped in the acting mode that jams all adversaries more on
evaluation seed set 0; it replaces a default only when it jams at least as much as that one (or forced).
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

from jam_agent.checkpoint import CheckpointError, load_policy, save_policy, training_mismatches, training_scenario
from jam_agent.policies import default_policy_name, repository_root, source_policy_dir
from jam_sim.config import ConfigError, ScenarioConfig

from .evaluate import evaluate
from .policies import first_policy_file

MODES = (("stochastic", "mappo"), ("deterministic", "mappo_det"))
INSTALL_NOTE = ("scripts/setup.sh (its colcon build) installs it into ros_ws/install for the nodes and `jam`; "
                "commit it to keep it")


class ShipRefused(ConfigError):
    """The policy would replace a default that jams more (`jam ship` exits 2; --force ships it)."""


def ship_target(cfg: ScenarioConfig, out: Optional[str]) -> Path:
    """``out``, else the scenario's default in the source tree's jam_agent/jam_agent/policies/."""
    if out:
        return Path(out)
    where = source_policy_dir()
    if where is None:
        raise ConfigError("cannot find the repository's source tree (jam_agent/jam_agent/policies/) from "
                          "jam_agent's location or $VIRTUAL_ENV: source its env.sh, or give --out FILE")
    try:
        return where / default_policy_name(cfg)
    except ValueError as err:
        raise ConfigError(str(err)) from None


def _load(policy: str, cfg: ScenarioConfig):
    try:
        path = first_policy_file(policy)
        ckpt = load_policy(path, cfg)
    except CheckpointError as err:
        raise ConfigError(str(err)) from None
    made_by = ckpt.metadata.get("strategy", "mappo")
    if made_by != "mappo":
        raise ConfigError(f"{path} is a '{made_by}' policy: a shipped default is one shared MAPPO actor "
                          "(jam train --strategy mappo)")
    return path, ckpt


def _score(cfg: ScenarioConfig, strategy: str, episodes: int, policy: Path, progress: bool) -> float:
    return evaluate(cfg, strategy, episodes, 1, str(policy), progress=progress)["all_jammed_pct"]["mean"]


def _current(cfg: ScenarioConfig, target: Path, episodes: int, progress: bool) -> Optional[dict]:
    """The default ``target`` would replace, in its own acting mode: None when there is none; its
    score None when it does not fit the scenario (it is replaced whatever the new one scores)."""
    if not target.exists():
        return None
    try:
        old = load_policy(target, cfg)
    except CheckpointError as err:
        return {"policy": str(target), "version": None, "acting_mode": None, "all_jammed_pct": None,
                "unusable": str(err)}
    strategy = dict(MODES)[old.acting_mode]
    return {"policy": str(target), "version": old.version, "acting_mode": old.acting_mode,
            "all_jammed_pct": _score(cfg, strategy, episodes, target, progress)}


def _origin(path: Path) -> str:
    """The shipped file's ``shipped_from``: repository-relative when it lies in the checkout."""
    root, p = repository_root(), path.resolve()
    return p.relative_to(root).as_posix() if root is not None and p.is_relative_to(root) else str(path)


def ship_policy(cfg: ScenarioConfig, policy: str, out: Optional[str] = None, episodes: int = 100,
                progress: bool = True, force: bool = False) -> dict:
    """Write ``policy`` (a file or run directory) as ``cfg``'s shipped default (or to ``out``) in the
    acting mode that jams all adversaries more on evaluation seed set 0 (agents with action_mode auto
    act in it), recording its training scenario. Refused up front when it does not fit ``cfg`` or is
    not a MAPPO actor; ShipRefused when it jams less than the file it would replace, unless ``force``."""
    path, ckpt = _load(policy, cfg)
    target = ship_target(cfg, out)
    mismatches = [str(m) for m in training_mismatches(ckpt.metadata, cfg, path)]
    scores = {mode: _score(cfg, strategy, episodes, path, progress) for mode, strategy in MODES}
    mode = max(scores, key=scores.get)
    current = _current(cfg, target, episodes, progress)
    old_pct = None if current is None else current["all_jammed_pct"]
    if old_pct is not None and scores[mode] < old_pct and not force:
        raise ShipRefused(f"not shipped: {path} jams all adversaries {scores[mode]:.2f} % of steps ({mode}, "
                          f"{episodes} episodes of evaluation seed set 0), less than the {old_pct:.2f} % of the "
                          f"{current['acting_mode']} default it would replace ({target}, version "
                          f"{current['version']}); --force replaces it anyway")
    meta = {k: v for k, v in ckpt.metadata.items() if k in ("strategy", "recipe", "seed")}
    trained = training_scenario(ckpt.metadata, path)
    if trained is not None:
        meta["scenario_config"] = trained.model_dump_json()
    version = save_policy(target, ckpt.actor, cfg, int(ckpt.metadata["training_episodes"]),
                          ckpt.metadata["observation"],
                          extra_metadata={**meta, "acting_mode": mode, "shipped_from": _origin(path)})
    return {"policy": str(target), "scenario": cfg.name, "version": version, "acting_mode": mode,
            "all_jammed_pct": scores[mode], **{f"all_jammed_pct_{m}": v for m, v in scores.items()},
            "episodes": episodes, "replaced": current, "forced": bool(force and old_pct is not None
                                                                      and scores[mode] < old_pct),
            "training_mismatches": mismatches, "installed_by": None if out else INSTALL_NOTE}


def ship_lines(result: dict) -> list[str]:
    """What `jam ship` did, for people (stderr): what it wrote, what it replaced, old vs new."""
    new = f"{result['all_jammed_pct']:.2f} % all jammed ({result['acting_mode']}, {result['episodes']} episodes)"
    lines = [f"jam ship: wrote {result['policy']} (version {result['version']}, {new})"]
    old = result["replaced"]
    if old is None:
        lines.append(f"jam ship: no default for scenario '{result['scenario']}' before: none replaced")
    elif old["all_jammed_pct"] is None:
        lines.append(f"jam ship: replaced {old['policy']}, which was unusable ({old['unusable']})")
    else:
        lines.append(f"jam ship: replaced {old['policy']} version {old['version']} ({old['acting_mode']}): all jammed "
                     f"{old['all_jammed_pct']:.2f} % -> {result['all_jammed_pct']:.2f} %"
                     + (" (--force: the new one jams less)" if result["forced"] else ""))
    lines += [f"jam ship: warning: trained elsewhere than this scenario - {m}" for m in result["training_mismatches"]]
    if result["installed_by"]:
        lines.append(f"jam ship: {result['installed_by']}")
    return lines
