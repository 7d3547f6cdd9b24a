"""One typed configuration schema for library, nodes, CLI and trainer.

Every number of ../shared/SPEC.md is a default here, never a constant in code.
Presets are YAML files holding only what differs from these defaults.
Angles are radians unless the field name says ``_deg``.
"""
from __future__ import annotations

import difflib
import math
import os
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

PRESET_DIR = Path(__file__).parent / "presets"
RECIPE_DIR = PRESET_DIR / "recipes"


class ConfigError(ValueError):
    """A configuration that does not fit the schema; the message names the field."""


def project_root() -> Path:
    """The checkout the project runs from, which relative default paths (results/runs, docs) are
    under whatever the current directory: $JAM_ROOT (env.sh exports it), else the nearest directory
    above this package holding env.sh and bin/jam (the source tree, or the colcon install space
    inside it), else the current directory."""
    if os.environ.get("JAM_ROOT"):
        return Path(os.environ["JAM_ROOT"])
    for parent in Path(__file__).resolve().parents:
        if (parent / "env.sh").is_file() and (parent / "bin" / "jam").is_file():
            return parent
    return Path.cwd()


def project_path(relative: str | Path) -> Path:
    """``relative`` under project_root(): a default path that does not depend on the current directory."""
    return project_root() / relative


class _Strict(BaseModel):
    # extra="forbid": an unknown field is an error; strict: "1" or true is not a number;
    # no inf/NaN anywhere. Tuples are lax only so that YAML lists can fill them.
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, strict=True, allow_inf_nan=False)


# YAML gives lists; strict mode alone would demand tuples. The items stay strict numbers.
Point = Annotated[tuple[float, float], Field(strict=False)]
Sizes = Annotated[tuple[int, ...], Field(strict=False)]


class JammerConfig(_Strict):
    position: Point
    facing: float = Field(description="facing of the body +x axis in the world frame, rad (REP 103, CCW from +x)")


def _default_jammers() -> list[JammerConfig]:
    return [JammerConfig(position=(0.0, 50.0), facing=0.0), JammerConfig(position=(100.0, 50.0), facing=math.pi)]


class WorldConfig(_Strict):
    region_size: float = Field(100.0, gt=0, description="square region [0, size]^2")
    jammers: list[JammerConfig] = Field(default_factory=_default_jammers, min_length=1)
    num_adversaries: int = Field(2, ge=1, le=64, description="M; index 0 is the leader")
    leader_start: Point = (50.0, 60.0)
    follower_start: Point = (50.0, 40.0)
    follower_spacing: float = Field(10.0, ge=0, description="further followers start this far below follower 1")
    step_length: float = Field(1.0, gt=0)
    turn_angle_deg: float = Field(10.0, ge=0, le=180)
    repeat_prob: float = Field(0.5, ge=0, le=1, description="v: probability of repeating the previous action")
    follower_aim_prob: float = Field(0.05, ge=0, le=1, description="xi: follower aims behind the leader")
    follow_distance: float = Field(10.0, ge=0, description="u_dist: aim point behind the leader")
    episode_steps: int = Field(400, ge=1)

    @model_validator(mode="after")
    def _starts_inside(self) -> "WorldConfig":
        for name in ("leader_start", "follower_start"):
            x, y = getattr(self, name)
            if not (0 <= x <= self.region_size and 0 <= y <= self.region_size):
                raise ValueError(f"{name} {getattr(self, name)} lies outside the region [0, {self.region_size}]^2")
        # further followers start follower_spacing apart below the first; one below the region was
        # silently clipped onto its edge, on top of another (jammers may stand off outside)
        last_y = self.follower_start[1] - max(0, self.num_adversaries - 2) * self.follower_spacing
        if last_y < 0:
            raise ValueError(f"follower {self.num_adversaries - 1} would start at y = {last_y:g}, below the region: "
                             f"with {self.num_adversaries} adversaries, follower_start y >= "
                             f"{(self.num_adversaries - 2) * self.follower_spacing:g} or a smaller follower_spacing")
        return self

    @property
    def num_jammers(self) -> int:
        return len(self.jammers)


class BeamConfig(_Strict):
    beamwidth_deg: float = Field(30.0, gt=0, le=180, description="full main-lobe width")
    max_slew_deg: Optional[float] = Field(None, gt=0, description="per-step limit on |delta|; None = no limit")

    @property
    def half_width(self) -> float:
        return math.radians(self.beamwidth_deg) / 2.0

    @property
    def max_slew(self) -> float:
        """The per-step limit on |delta| in radians (inf when there is none)."""
        return math.inf if self.max_slew_deg is None else math.radians(self.max_slew_deg)


class SensingConfig(_Strict):
    bearing_noise_std: float = Field(0.1, ge=0, description="p_m, rad (a standard deviation)")
    frame: Literal["body", "mirror"] = Field(
        "body", description="body: rotate into each jammer's frame; mirror: reflect jammers facing -x instead"
    )


class RewardConfig(_Strict):
    mode: Literal["individual", "team"] = "individual"


class FilterConfig(_Strict):
    num_particles: int = Field(500, ge=1)
    process_noise_std: float = Field(0.03, ge=0, description="p_p, rad")
    resampling: Literal["multinomial", "systematic", "stratified"] = "multinomial"
    encoding: Literal["paper", "wrapped", "cossin", "relative"] = Field(
        "paper", description="paper: mean in [0,2pi) + variance; wrapped: mean in (-pi,pi]; cossin: cos, sin, "
                             "variance; relative: wrap(mean - beam) + variance"
    )


class PolicyConfig(_Strict):
    """Actor and critic networks. The defaults are the paper's (Table II); the rest are options of
    the training recipes (jam_sim/presets/recipes/)."""

    actor_hidden: Sizes = (128, 128)
    critic_hidden: Sizes = (256, 256)
    log_std_init: float = -1.0
    log_std_min: float = -5.0
    log_std_max: float = 1.0
    log_std_mode: Literal["state", "parameter"] = Field(
        "state", description="state: the actor's second output (paper); parameter: one learned, state-independent log-std")
    init: Literal["default", "orthogonal"] = Field(
        "default", description="default: torch's Linear init; orthogonal: gain sqrt(2) hidden, 0.01 actor / 1 critic output")
    input_normalization: bool = Field(
        False, description="actor and critic inputs standardised by running mean/std (frozen into the policy file)")
    jammer_index: bool = Field(False, description="the actor also sees its own jammer's one-hot index")
    belief_velocity: bool = Field(
        False, description="the actor also sees how each belief mean moved since the last step (wrapped, rad)")
    adversary_order: Literal["fixed", "own_first", "own_then_unowned"] = Field(
        "fixed", description="fixed: adversaries in index order (paper); own_first: jammer w lists adversary "
                             "w mod M first, then the rest in cyclic order (a convention fixed in advance, as the "
                             "heuristic's; with jammer_index the leader stays identifiable); own_then_unowned: "
                             "own first, then the adversaries no jammer owns, then the other jammers' own")
    critic_input: Literal["beliefs", "global_state", "both"] = Field(
        "beliefs", description="beliefs: all jammers' actor inputs (paper); global_state: true positions, all beams "
                               "and the time; both: the two concatenated (training only: CTDE)")

    @field_validator("actor_hidden", "critic_hidden")
    @classmethod
    def _positive(cls, v: tuple[int, ...]) -> tuple[int, ...]:
        if not v or any(h < 1 for h in v):
            raise ValueError("hidden layer sizes must be a non-empty list of positive integers")
        return v


class TrainingConfig(_Strict):
    """PPO hyperparameters (paper Table II); GAE lambda is not in the paper (SPEC default 0.95).

    The defaults are the ``paper`` recipe; every other option below is off there.
    """

    recipe: str = Field("paper", description="name of the training recipe applied (jam_sim/presets/recipes/)")

    discount: float = Field(0.99, ge=0, le=1)
    gae_lambda: float = Field(0.95, ge=0, le=1)
    clip: float = Field(0.1, gt=0)
    entropy_coef: float = Field(1e-5, ge=0)
    actor_lr: float = Field(5e-4, gt=0)
    critic_lr: float = Field(1e-3, gt=0)
    value_coef: float = Field(0.5, ge=0)
    epochs: int = Field(2, ge=1)
    minibatch_size: int = Field(25, ge=1, description="samples (one jammer's step) per gradient step")
    episodes: int = Field(5000, ge=1)
    episodes_per_update: int = Field(10, ge=1, description="episodes collected (in parallel) per PPO update")
    max_grad_norm: Optional[float] = Field(0.5, gt=0, description="gradient clipping; None = off (not in the paper)")
    normalize_advantages: bool = True
    checkpoint_every: int = Field(50, ge=1, description="updates between resumable checkpoints")
    num_minibatches: Optional[int] = Field(
        None, ge=1, description="split each epoch's samples into this many minibatches (overrides minibatch_size)")
    separate_optimizers: bool = Field(
        False, description="actor and critic each with their own Adam and gradient clip (else one joint clip)")
    actor_max_grad_norm: Optional[float] = Field(0.5, gt=0, description="actor clip with separate_optimizers")
    critic_max_grad_norm: Optional[float] = Field(0.5, gt=0, description="critic clip with separate_optimizers")
    value_normalization: bool = Field(False, description="critic learns returns standardised by running mean/std")
    value_loss: Literal["mse", "huber"] = "mse"
    huber_delta: float = Field(10.0, gt=0, description="Huber threshold, in the (normalised) value's units")
    lr_annealing: bool = Field(False, description="learning rates fall linearly to 0 over the training episodes")
    entropy_coef_final: Optional[float] = Field(
        None, ge=0, description="entropy coefficient reached linearly at the end of training; None = constant")
    train_reward: Literal["scenario", "team", "team_all_jammed"] = Field(
        "scenario", description="reward the learner optimises: the scenario's reward.mode, team (k jammed by "
                                "any jammer, else -M; same for all jammers), or team_all_jammed (team, plus M "
                                "when all M are jammed). Reported metrics are unchanged")
    imitation_teacher: Optional[Literal["heuristic", "heuristic_unowned", "oracle"]] = Field(
        None, description="warm start: before PPO the actor regresses onto this baseline's actions, taken on "
                          "its own inputs (the oracle is a privileged teacher, used in training only); None = off")
    imitation_episodes: int = Field(0, ge=0, description="teacher episodes of the warm start (environment "
                                                         "interactions on top of training.episodes)")
    imitation_epochs: int = Field(20, ge=1, description="passes over the teacher's samples")

    @model_validator(mode="after")
    def _teacher_has_episodes(self) -> "TrainingConfig":
        if (self.imitation_teacher is None) != (self.imitation_episodes == 0):
            raise ValueError("imitation_teacher and imitation_episodes go together: a teacher needs episodes > 0, "
                             "episodes need a teacher")
        return self


class ScenarioConfig(_Strict):
    name: str = "paper_2v2"
    world: WorldConfig = WorldConfig()
    beam: BeamConfig = BeamConfig()
    sensing: SensingConfig = SensingConfig()
    reward: RewardConfig = RewardConfig()
    filter: FilterConfig = FilterConfig()
    policy: PolicyConfig = PolicyConfig()
    training: TrainingConfig = TrainingConfig()

    @property
    def num_jammers(self) -> int:
        return self.world.num_jammers

    @property
    def num_adversaries(self) -> int:
        return self.world.num_adversaries

    def with_overrides(self, overrides: dict[str, Any]) -> "ScenarioConfig":
        """A copy with dotted-path overrides, e.g. {"sensing.bearing_noise_std": 0.2}."""
        nested = _expand_dotted(overrides)
        check_override_fields(nested, "override")
        return from_dict(_deep_merge(self.model_dump(mode="python"), nested), overridden=_leaf_keys(nested),
                         override_source="override")

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False)


def _expand_dotted(overrides: dict[str, Any]) -> dict[str, Any]:
    nested: dict[str, Any] = {}
    for key, value in overrides.items():
        node = nested
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return nested


def _without(data: dict[str, Any], fields: dict[str, Any]) -> dict[str, Any]:
    """``data`` without the leaf fields that the nested mapping ``fields`` holds."""
    out = dict(data)
    for key, value in fields.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _without(out[key], value)
        else:
            out.pop(key, None)
    return out


def _deep_merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


# -- overrides: checked against the schema before they are merged, so that their errors name them --
def _section(annotation) -> Optional[type[BaseModel]]:
    return annotation if isinstance(annotation, type) and issubclass(annotation, BaseModel) else None


def _is_sequence(annotation) -> bool:
    return getattr(annotation, "__origin__", annotation) in (list, tuple)


def _field_names(model: type[BaseModel] = ScenarioConfig, prefix: str = "") -> list[str]:
    """Every dotted field name of the schema, sections included."""
    names = []
    for name, info in model.model_fields.items():
        names.append(prefix + name)
        sub = _section(info.annotation)
        if sub is not None:
            names += _field_names(sub, f"{prefix}{name}.")
    return names


def _unknown_field(dotted: str, model: type[BaseModel], prefix: str, source: str) -> ConfigError:
    """An unknown field, with the close matches of its name: in its section, or the same or a close
    name elsewhere (e.g. bearing_noise_std -> sensing.bearing_noise_std)."""
    leaf = dotted[len(prefix):].split(".")[0]
    here = [prefix + n for n in difflib.get_close_matches(leaf, list(model.model_fields), n=3, cutoff=0.6)]
    anywhere = [n for n in _field_names() if difflib.SequenceMatcher(None, leaf, n.rsplit(".", 1)[-1]).ratio() >= 0.85]
    matches = list(dict.fromkeys(here + anywhere))[:4]
    message = f"unknown field '{dotted}' (from {source})"
    if matches:
        return ConfigError(f"{message}; did you mean {' or '.join(repr(m) for m in matches)}?")
    section = f"'{prefix.rstrip('.')}'" if prefix else "a scenario"
    return ConfigError(f"{message}; the fields of {section}: {', '.join(model.model_fields)}")


def _did_you_mean(dotted: str) -> str:
    """'; did you mean ...?' for an unknown field of a scenario file: the fields of its section with a
    close name, else a close name in any section (as an unknown --set field is answered)."""
    section, _, leaf = dotted.rpartition(".")
    names = _field_names()
    here = [n for n in names if n.rpartition(".")[0] == section]
    matches = difflib.get_close_matches(dotted, here, n=3, cutoff=0.8) or [
        n for n in names if difflib.SequenceMatcher(None, leaf, n.rsplit(".", 1)[-1]).ratio() >= 0.85][:3]
    return f"; did you mean {' or '.join(repr(m) for m in matches)}?" if matches else ""


def _example(info) -> str:
    value = info.get_default(call_default_factory=True)
    if isinstance(value, (list, tuple)):
        value = [v.model_dump(mode="json") if isinstance(v, BaseModel) else v for v in value]
    return yaml.safe_dump(value, default_flow_style=True, sort_keys=False, width=10_000).strip()


def check_override_fields(nested: dict[str, Any], source: str = "overrides",
                          model: type[BaseModel] = ScenarioConfig, prefix: str = "") -> None:
    """ConfigError naming the override (and ``source``) for a field the schema does not have, or for
    an item of a list (a list is given whole)."""
    for key, value in nested.items():
        dotted = f"{prefix}{key}"
        info = model.model_fields.get(str(key))
        if info is None:
            raise _unknown_field(dotted, model, prefix, source)
        if not isinstance(value, dict):
            continue
        sub = _section(info.annotation)
        if sub is not None:
            check_override_fields(value, source, sub, dotted + ".")
        elif _is_sequence(info.annotation):
            raise ConfigError(f"field '{dotted}' (from {source}) is a list: {source} sets it whole, as a YAML list, "
                              f"not an item of it; e.g. {source} '{dotted}={_example(info)}'")
        else:
            raise ConfigError(f"unknown field '{dotted}.{next(iter(value))}' (from {source}): '{dotted}' is a value, "
                              "not a section")


def _leaf_keys(nested: dict[str, Any], prefix: str = "") -> list[str]:
    keys = []
    for key, value in nested.items():
        if isinstance(value, dict) and value:
            keys += _leaf_keys(value, f"{prefix}{key}.")
        else:
            keys.append(f"{prefix}{key}")
    return keys


def _blames(field: str, overridden) -> bool:
    """Whether the error at ``field`` comes from an override (the field, inside it, or a section
    check over it)."""
    return any(field == k or field.startswith(k + ".") or k.startswith(field + ".") for k in overridden)


def _format_error(err: ValidationError, source: str, overridden=(), override_source: str = "overrides") -> str:
    problems = []  # (blamed on the overrides, field, what is wrong)
    for e in err.errors():
        field = ".".join(str(p) for p in e["loc"]) or "<root>"
        got = f" (got {e['input']!r})" if "input" in e and not isinstance(e["input"], dict) else ""
        why = f"{e['msg']}{got}" + (_did_you_mean(field) if e.get("type") == "extra_forbidden" else "")
        problems.append((_blames(field, overridden), field, why))
    if all(blamed for blamed, _, _ in problems):  # the overrides' fault alone: the preset is not named
        return f"invalid {override_source} value: " + "; ".join(f"field '{f}': {why}" for _, f, why in problems)
    return f"invalid scenario configuration ({source}): " + "; ".join(
        f"field '{f}'{f' (from {override_source})' if blamed else ''}: {why}" for blamed, f, why in problems)


def from_dict(data: dict[str, Any], source: str = "dict", overridden=(), override_source: str = "overrides") -> ScenarioConfig:
    """``overridden``: the dotted fields set by overrides, which an error in them is blamed on."""
    if not isinstance(data, dict):
        raise ConfigError(f"invalid scenario configuration ({source}): expected a mapping, got {type(data).__name__}")
    try:
        return ScenarioConfig.model_validate(data)
    except ValidationError as err:
        raise ConfigError(_format_error(err, source, overridden, override_source)) from None


def parse_overrides(items) -> dict[str, Any]:
    """["field.path=value", ...] (values in YAML) -> {"field.path": value}; empty items are ignored."""
    out: dict[str, Any] = {}
    for item in items or []:
        if not item:
            continue
        key, sep, value = str(item).partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"override '{item}' is not FIELD=VALUE (e.g. sensing.bearing_noise_std=0.2)")
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError as err:
            raise ConfigError(f"override '{item}': the value is not valid YAML ({err})") from None
    return out


def preset_names() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def recipe_names() -> list[str]:
    return sorted(p.stem for p in RECIPE_DIR.glob("*.yaml"))


def load_recipe(name: str) -> dict[str, Any]:
    """A training recipe: nested field values (training, policy, filter) layered over a scenario."""
    path = RECIPE_DIR / f"{name}.yaml"
    if not path.exists():
        raise ConfigError(f"unknown training recipe '{name}'; recipes: {', '.join(recipe_names())}")
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"recipe file {path} must hold a mapping")
    return data


def apply_recipe(data: dict[str, Any], recipe: Optional[str], overrides: Optional[dict[str, Any]] = None) -> dict:
    """Layer scenario < recipe < overrides. The recipe is ``recipe``, else the one the overrides or
    the scenario name (training.recipe); the paper recipe is the schema's defaults."""
    over = _expand_dotted(overrides or {})
    name = recipe or over.get("training", {}).get("recipe") or (data.get("training") or {}).get("recipe") or "paper"
    if not isinstance(name, str):
        raise ConfigError(f"field 'training.recipe': expected a recipe name, got {name!r}")
    own = (data.get("training") or {}).get("recipe")
    if isinstance(own, str) and own != name and own in recipe_names():  # a name no recipe has: nothing of it to undo
        # a file made with another recipe (a dumped configuration holds every field): the fields that
        # recipe sets go back to their defaults first, or `--recipe paper` (which sets none) would
        # keep the other recipe's values under the paper recipe's name
        data = _without(data, load_recipe(own))
    merged = _deep_merge(_deep_merge(data, load_recipe(name)), over)
    merged.setdefault("training", {})
    merged["training"] = {**merged["training"], "recipe": name}
    return merged


def load_scenario(name_or_path: str | Path = "paper_2v2", overrides: Optional[dict[str, Any]] = None,
                  recipe: Optional[str] = None, override_source: str = "overrides") -> ScenarioConfig:
    """A preset by name (``paper_2v2``) or a YAML file by path, then a training recipe (``recipe``, or
    the one the file or the overrides name in training.recipe; default paper), then dotted overrides
    (``override_source``: where they came from, as an error about one names it, e.g. "--set" for
    the CLI's)."""
    path = Path(name_or_path)
    if not path.suffix:
        path = PRESET_DIR / f"{name_or_path}.yaml"
        if not path.exists():
            raise ConfigError(f"unknown scenario preset '{name_or_path}'; presets: {', '.join(preset_names())}")
    try:
        text = path.read_text()
    except OSError as err:
        raise ConfigError(f"cannot read scenario file {path}: {err.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"scenario file {path} is not valid YAML: {err}") from None
    if data is None:  # an empty document: all defaults
        data = {}
    nested = _expand_dotted(overrides or {})
    check_override_fields(nested, override_source)  # before the file: an override's error names it, not the preset
    if isinstance(data, dict):
        data.setdefault("name", path.stem)
        if isinstance(data.get("training", {}), dict):
            data = apply_recipe(data, recipe, overrides)
    # training.recipe is --recipe's field: the recipe's own values are not the override's
    return from_dict(data, source=str(path), overridden=[k for k in _leaf_keys(nested) if k != "training.recipe"],
                     override_source=override_source)
