"""Policy checkpoints: safetensors (tensors + string metadata), loaded without executing code.

Layout: tensors "actor.<param>" (and, in a trainer's resume state only, "critic<i>.*", "actor<i>.*"
for IPPO's other actors, "optim<j>.<idx>.<name>", "valuenorm.*", "actorstats.*", "criticstats.*");
metadata: format, scenario, encoding, observation, dimensions, training episodes and a
version hash of the actor weights. A file that does not fit the scenario is refused with a reason.
load_policy gives the trainer's torch Actor; load_acting_policy the FrozenActor an agent acts with,
from the same file and checks, without importing torch.
"""
from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple, Optional

import numpy as np
from safetensors import SafetensorError, safe_open

from jam_sim.config import ConfigError, PolicyConfig, ScenarioConfig, from_dict, load_scenario, preset_names

from .acting import FrozenActor
from .observation import InputFormat

if TYPE_CHECKING:  # torch for the trainer's side only (load_policy, save_policy)
    import torch

    from .actor import Actor

FORMAT = "jam-policy"
FORMAT_VERSION = "1"
REQUIRED = ("format", "format_version", "scenario", "encoding", "observation", "num_adversaries", "input_dim",
            "actor_hidden", "log_std_min", "log_std_max", "training_episodes", "version")


class CheckpointError(ConfigError):
    """A checkpoint that cannot be used; the message says why.  A ConfigError: what was asked for
    (a policy file, with a scenario) does not fit, and the command line reports it as one."""


class _PolicyFile:
    metadata: dict[str, str]

    @property
    def version(self) -> str:
        return self.metadata["version"]

    @property
    def acting_mode(self) -> str:
        """The mode this policy jams best in (set when a policy is shipped); stochastic by default."""
        return "deterministic" if self.metadata.get("acting_mode") == "deterministic" else "stochastic"


@dataclass
class PolicyCheckpoint(_PolicyFile):
    """A policy file for training and evaluation: the torch Actor (load_policy)."""
    actor: Actor
    metadata: dict[str, str]
    extra: dict[str, torch.Tensor]  # critic / optimizer tensors, if any


@dataclass
class ActingPolicy(_PolicyFile):
    """A policy file for acting: the FrozenActor (load_acting_policy, no torch)."""
    actor: FrozenActor
    metadata: dict[str, str]


def weights_version(state: dict) -> str:
    """A short hash of the actor weights (torch tensors or numpy arrays, the same hash): names, shapes
    and float32 bytes."""
    h = hashlib.sha256()
    for k in sorted(state):
        v = state[k]
        t = np.ascontiguousarray(v.detach().cpu().numpy() if hasattr(v, "detach") else v, dtype=np.float32)
        h.update(k.encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.tobytes())
    return h.hexdigest()[:12]


def save_policy(path, actor: Actor, cfg: ScenarioConfig, training_episodes: int = 0,
                observation: str = "belief", extra: Optional[dict[str, torch.Tensor]] = None,
                extra_metadata: Optional[dict[str, str]] = None) -> str:
    """Write a checkpoint atomically (temp file + rename); returns its version."""
    from safetensors.torch import save_file

    actor_state = {k: v.detach().contiguous().cpu() for k, v in actor.state_dict().items()}
    version = weights_version(actor_state)
    meta = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "scenario": cfg.name,
        "encoding": actor.encoding, "observation": observation,
        "num_adversaries": str(cfg.num_adversaries), "input_dim": str(actor.input_dim),
        "actor_hidden": json.dumps(list(actor.cfg.actor_hidden)),
        "log_std_min": repr(actor.cfg.log_std_min), "log_std_max": repr(actor.cfg.log_std_max),
        "log_std_init": repr(actor.cfg.log_std_init),
        # the actor's own architecture and input format: older files lack these (the paper defaults)
        "log_std_mode": actor.cfg.log_std_mode, "input_normalization": json.dumps(actor.cfg.input_normalization),
        "jammer_index_size": str(actor.index_size), "adversary_order": actor.adversary_order,
        "belief_velocity": json.dumps(actor.belief_velocity),
        **({} if actor.process_noise_std is None else {"filter_process_noise_std": repr(actor.process_noise_std)}),
        "training_episodes": str(int(training_episodes)), "version": version,
        **{k: str(v) for k, v in (extra_metadata or {}).items()},
    }
    tensors = {f"actor.{k}": v for k, v in actor_state.items()}
    for k, v in (extra or {}).items():
        tensors[k if "." in k else f"extra.{k}"] = v.detach().contiguous().cpu()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    save_file(tensors, str(tmp), metadata=meta)
    tmp.chmod(0o666 & ~_umask())  # safetensors writes 0600: a shipped or installed policy must be readable
    tmp.replace(path)
    return version


def _umask() -> int:
    """This process's umask, read without setting it (os.umask would change it for every thread)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return 0o022


def read_metadata(path) -> dict[str, str]:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        with safe_open(str(path), framework="np") as f:  # the metadata alone: no torch
            meta = f.metadata() or {}
    except (SafetensorError, OSError, ValueError) as err:
        raise CheckpointError(f"{path}: not a safetensors checkpoint ({err})") from None
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a jam policy (format {meta.get('format')!r})")
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path}: format version {meta.get('format_version')!r}, this build reads {FORMAT_VERSION}")
    missing = [k for k in REQUIRED if k not in meta]
    if missing:
        raise CheckpointError(f"{path}: metadata lacks {', '.join(missing)}")
    return meta


def _flag(meta: dict[str, str], key: str) -> bool:
    """A JSON boolean of the metadata; files older than the key hold the paper default, false."""
    value = meta.get(key, "false")
    if value not in ("true", "false"):
        raise CheckpointError(f"bad policy metadata: {key} = {value!r} (true or false)")
    return value == "true"


def _int(meta: dict[str, str], key: str, default: str | None = None) -> int:
    value = meta.get(key, default)
    try:
        return int(value)
    except (TypeError, ValueError):
        raise CheckpointError(f"bad policy metadata: {key} = {value!r} (an integer)") from None


def check_compatible(meta: dict[str, str], cfg: ScenarioConfig, observation: str = "belief", source: str = "") -> None:
    """Refuse a policy whose inputs do not fit this scenario (adversaries, jammers, observation).

    The belief encoding and the jammer index are the policy's own (recorded in the file): the team
    encodes its filters' beliefs the way the policy was trained, whatever the scenario's default.
    """
    from .encoding import ENCODINGS
    from .observation import observation_dim

    problems = []
    if _int(meta, "num_adversaries") != cfg.num_adversaries:
        problems.append(f"trained for {meta['num_adversaries']} adversaries, scenario has {cfg.num_adversaries}")
    if meta["observation"] != observation:
        problems.append(f"observation '{meta['observation']}', agent uses '{observation}'")
    if meta["encoding"] not in ENCODINGS:
        problems.append(f"unknown belief encoding '{meta['encoding']}'")
    index_size = _int(meta, "jammer_index_size", "0")
    if index_size and index_size != cfg.num_jammers:
        problems.append(f"trained with the index of {index_size} jammers, scenario has {cfg.num_jammers}")
    if not problems:
        expected_dim = observation_dim(meta["encoding"], cfg.num_adversaries, observation, index_size,
                                       _flag(meta, "belief_velocity"))
        if _int(meta, "input_dim") != expected_dim:
            problems.append(f"input_dim {meta['input_dim']}, scenario needs {expected_dim}")
    if problems:
        raise CheckpointError(f"{source or 'checkpoint'} does not fit scenario '{cfg.name}': " + "; ".join(problems))


def _policy_format(path, meta: dict[str, str]) -> tuple[PolicyConfig, int, InputFormat]:
    """The actor's architecture, input size and input format as the metadata records them."""
    try:
        hidden = tuple(int(h) for h in json.loads(meta["actor_hidden"]))
        index_size = int(meta.get("jammer_index_size", "0"))
        pcfg = PolicyConfig(actor_hidden=hidden, log_std_min=float(meta["log_std_min"]),
                            log_std_max=float(meta["log_std_max"]),
                            log_std_init=float(meta.get("log_std_init", "-1.0")),
                            log_std_mode=meta.get("log_std_mode", "state"),
                            input_normalization=_flag(meta, "input_normalization"),
                            jammer_index=index_size > 0, adversary_order=meta.get("adversary_order", "fixed"),
                            belief_velocity=_flag(meta, "belief_velocity"))
        pp = meta.get("filter_process_noise_std")
        fmt = InputFormat(meta["encoding"], index_size, pcfg.adversary_order, pcfg.belief_velocity,
                          None if pp is None else float(pp))
        return pcfg, int(meta["input_dim"]), fmt
    except (ValueError, TypeError) as err:  # pydantic's ValidationError is a ValueError
        raise CheckpointError(f"{path}: bad policy metadata ({err})") from None


def _read_tensors(path, framework: str, prefix: str = "") -> dict:
    """The tensors whose names start with ``prefix``; CheckpointError for what safetensors cannot read
    (a dtype numpy lacks, such as bfloat16, or a cut file)."""
    try:
        with safe_open(str(path), framework=framework) as f:
            return {k: f.get_tensor(k) for k in f.keys() if k.startswith(prefix)}
    except (SafetensorError, OSError, ValueError, TypeError) as err:
        raise CheckpointError(f"{path}: unreadable tensors ({type(err).__name__}: {err})") from None


def _check_weights(path, meta: dict[str, str], actor_state: dict) -> None:
    if not all(np.isfinite(v.detach().cpu().numpy() if hasattr(v, "detach") else v).all() for v in actor_state.values()):
        raise CheckpointError(f"{path}: actor weights contain NaN or inf")
    if weights_version(actor_state) != meta["version"]:
        raise CheckpointError(f"{path}: weights do not match the recorded version {meta['version']} (corrupt?)")


def load_policy(path, cfg: Optional[ScenarioConfig] = None, observation: str = "belief") -> PolicyCheckpoint:
    """Load and validate; with ``cfg``, also refuse a policy that does not fit the scenario."""
    from .actor import Actor

    meta = read_metadata(path)
    if cfg is not None:
        check_compatible(meta, cfg, observation, source=str(path))
    pcfg, input_dim, fmt = _policy_format(path, meta)
    actor = Actor(input_dim, pcfg, fmt.encoding, fmt.index_size, fmt.process_noise_std)
    tensors = _read_tensors(path, "pt")
    actor_state = {k[len("actor."):]: v for k, v in tensors.items() if k.startswith("actor.")}
    try:
        actor.load_state_dict(actor_state, strict=True)
    except RuntimeError as err:
        raise CheckpointError(f"{path}: actor weights do not match the metadata ({err})") from None
    _check_weights(path, meta, actor_state)
    extra = {k: v for k, v in tensors.items() if not k.startswith("actor.")}
    return PolicyCheckpoint(actor.eval(), meta, extra)


def load_acting_policy(path, cfg: Optional[ScenarioConfig] = None, observation: str = "belief") -> ActingPolicy:
    """load_policy's file and checks, for acting: the FrozenActor, read as numpy arrays (no torch)."""
    meta = read_metadata(path)
    if cfg is not None:
        check_compatible(meta, cfg, observation, source=str(path))
    pcfg, input_dim, fmt = _policy_format(path, meta)
    actor_state = {k[len("actor."):]: v for k, v in _read_tensors(path, "np", "actor.").items()}  # not a critic's
    try:
        frozen = FrozenActor.from_state(actor_state, pcfg, input_dim, fmt)
    except ValueError as err:
        raise CheckpointError(f"{path}: actor weights do not match the metadata ({err})") from None
    _check_weights(path, meta, actor_state)
    return ActingPolicy(frozen, meta)


def untrained_version(seed: int) -> str:
    return f"untrained-seed{int(seed)}"




# -- what a policy was trained on ---------------------------------------------------------------
# The scenario fields that change what the actor sees or how the world it acts in moves: a policy
# used where one of them differs from its training acts outside what it learned. Not compared: the
# episode length (the actor does not see time), the reward (it scores, it does not move anything),
# the filter's process noise and belief encoding (the policy's own: the team uses the file's), and
# the policy and training sections (the file's own architecture).
TRAINING_RELEVANT = ("world.region_size", "world.jammers", "world.num_adversaries", "world.leader_start",
                     "world.follower_start", "world.follower_spacing", "world.step_length", "world.turn_angle_deg",
                     "world.repeat_prob", "world.follower_aim_prob", "world.follow_distance",
                     "beam.beamwidth_deg", "beam.max_slew_deg", "sensing.bearing_noise_std", "sensing.frame",
                     "filter.num_particles", "filter.resampling")


class Mismatch(NamedTuple):
    """A training-relevant field whose value differs from the policy's training scenario."""
    field: str
    trained: Any
    now: Any

    def __str__(self) -> str:
        return f"{self.field}: trained {self.trained}, now {self.now}"


def _field(dump: dict, dotted: str):
    for part in dotted.split("."):
        dump = dump[part]
    return dump


def scenario_differences(trained: ScenarioConfig, cfg: ScenarioConfig) -> list[Mismatch]:
    """The TRAINING_RELEVANT fields where ``cfg`` (the scenario a policy is used in) differs from
    ``trained`` (the one it was trained in), in that order; empty when it is used as trained."""
    was, now = trained.model_dump(mode="json"), cfg.model_dump(mode="json")  # once: an agent's load runs this
    pairs = ((f, _field(was, f), _field(now, f)) for f in TRAINING_RELEVANT)
    return [Mismatch(f, a, b) for f, a, b in pairs if a != b]


_CELL = re.compile(r"_pm(\d+(?:\.\d*)?(?:e-?\d+)?)$")


def recorded_recipe(meta: dict[str, str]) -> str:
    """The recipe a policy file was trained with: its ``recipe``; the paper recipe's for a file that
    records none (files from before the recipe was recorded)."""
    return meta.get("recipe") or "paper"


def training_scenario(meta: dict[str, str], path=None) -> Optional[ScenarioConfig]:
    """The scenario a policy was trained in: its ``scenario_config`` (or a resume state's
    ``config``); for a file that records neither, its preset ``scenario`` with its ``recipe``, at
    the p_m of the sweep cell directory (<scenario>_pm<p_m>, jam sweep's layout) it lies in or was
    shipped from. None when that cannot be told (a scenario from a YAML file, a bad record)."""
    for key in ("scenario_config", "config"):
        if meta.get(key):
            try:
                return from_dict(json.loads(meta[key]), f"policy metadata {key}")
            except (ValueError, TypeError):
                return None
    name = meta.get("scenario", "")
    if name not in preset_names():
        return None
    overrides: dict[str, Any] = {}
    origin = meta.get("shipped_from") or path
    for d in Path(origin).parents if origin else ():
        m = _CELL.search(d.name)
        if m and d.name[:m.start()] == name:
            overrides["sensing.bearing_noise_std"] = float(m.group(1))
            break
    try:
        return load_scenario(name, overrides, recipe=recorded_recipe(meta))
    except (ConfigError, OSError, ValueError):
        return None


def training_mismatches(meta: dict[str, str], cfg: ScenarioConfig, path=None) -> list[Mismatch]:
    """Where ``cfg`` differs from the policy's training scenario (scenario_differences); a policy
    whose training scenario cannot be told, and that was trained for another scenario name, is
    reported as that one difference."""
    trained = training_scenario(meta, path)
    if trained is None:
        name = meta.get("scenario", "?")
        return [] if name == cfg.name else [Mismatch("scenario (its configuration is not recorded)", name, cfg.name)]
    return scenario_differences(trained, cfg)
