"""Tests of the scenario configuration schema (jam_sim.config; SPEC.md sections 1-3 defaults)."""
from __future__ import annotations

import math

import pytest
import yaml
from pydantic import ValidationError

from jam_sim.config import (
    PRESET_DIR,
    ConfigError,
    ScenarioConfig,
    from_dict,
    load_scenario,
    preset_names,
)

PRESETS = ["paper_2v2", "paper_2v2_beam15", "paper_2v2_beam45", "paper_2v3", "paper_2v4"]


# --------------------------------------------------------------------------------------------
# presets and SPEC defaults
# --------------------------------------------------------------------------------------------
def test_preset_names_lists_every_yaml_file():
    assert preset_names() == sorted(PRESETS)
    assert sorted(p.stem for p in PRESET_DIR.glob("*.yaml")) == sorted(PRESETS)


def test_default_preset_is_paper_2v2_with_spec_defaults():
    cfg = load_scenario()  # default argument
    assert cfg == load_scenario("paper_2v2")
    assert cfg.name == "paper_2v2"
    w = cfg.world
    assert w.region_size == 100.0
    assert cfg.num_jammers == 2 and w.num_jammers == 2
    assert w.jammers[0].position == (0.0, 50.0) and w.jammers[0].facing == 0.0
    assert w.jammers[1].position == (100.0, 50.0) and w.jammers[1].facing == math.pi
    assert cfg.num_adversaries == 2
    assert w.leader_start == (50.0, 60.0) and w.follower_start == (50.0, 40.0)
    assert w.follower_spacing == 10.0
    assert w.step_length == 1.0
    assert w.turn_angle_deg == 10.0
    assert w.repeat_prob == 0.5
    assert w.follower_aim_prob == 0.05
    assert w.follow_distance == 10.0
    assert w.episode_steps == 400
    assert cfg.beam.beamwidth_deg == 30.0
    assert cfg.beam.half_width == pytest.approx(math.radians(15.0), abs=1e-15)
    assert cfg.beam.max_slew_deg is None
    assert cfg.sensing.bearing_noise_std == 0.1
    assert cfg.sensing.frame == "body"
    assert cfg.reward.mode == "individual"
    f = cfg.filter
    assert (f.num_particles, f.process_noise_std, f.resampling, f.encoding) == (500, 0.03, "multinomial", "paper")
    assert cfg.policy.actor_hidden == (128, 128) and cfg.policy.critic_hidden == (256, 256)
    t = cfg.training
    assert (t.discount, t.gae_lambda, t.clip, t.entropy_coef) == (0.99, 0.95, 0.1, 1e-5)
    assert (t.actor_lr, t.critic_lr, t.value_coef) == (5e-4, 1e-3, 0.5)
    assert (t.epochs, t.minibatch_size, t.episodes) == (2, 25, 5000)


@pytest.mark.parametrize(
    "name, num_adv, beamwidth",
    [
        ("paper_2v2", 2, 30.0),
        ("paper_2v2_beam15", 2, 15.0),
        ("paper_2v2_beam45", 2, 45.0),
        ("paper_2v3", 3, 30.0),
        ("paper_2v4", 4, 30.0),
    ],
)
def test_every_preset_loads(name, num_adv, beamwidth):
    cfg = load_scenario(name)
    assert isinstance(cfg, ScenarioConfig)
    assert cfg.name == name
    assert cfg.num_adversaries == num_adv
    assert cfg.num_jammers == 2
    assert cfg.beam.beamwidth_deg == beamwidth
    # everything a preset does not mention stays at the SPEC default
    assert cfg.sensing.bearing_noise_std == 0.1
    assert cfg.world.repeat_prob == 0.5
    # a preset loaded by path is the same as by name
    assert load_scenario(PRESET_DIR / f"{name}.yaml") == cfg
    assert load_scenario(str(PRESET_DIR / f"{name}.yaml")) == cfg


def test_config_is_frozen():
    cfg = load_scenario("paper_2v2")
    with pytest.raises(ValidationError):
        cfg.world.num_adversaries = 3  # type: ignore[misc]


# --------------------------------------------------------------------------------------------
# unknown fields, wrong types, out-of-range values
# --------------------------------------------------------------------------------------------
def _error(data) -> str:
    with pytest.raises(ConfigError) as ei:
        from_dict(data)
    return str(ei.value)


def test_unknown_top_level_field_is_named():
    msg = _error({"wrld": {"num_adversaries": 2}})
    assert "'wrld'" in msg


def test_unknown_nested_field_is_named_by_path():
    msg = _error({"world": {"num_adversary": 3}})
    assert "world.num_adversary" in msg
    msg = _error({"sensing": {"bearing_noise": 0.2}})
    assert "sensing.bearing_noise" in msg


def test_unknown_field_inside_list_item_is_named_by_path():
    msg = _error({"world": {"jammers": [{"position": [0, 50], "facing": 0.0, "facng": 1.0}]}})
    assert "world.jammers.0.facng" in msg


def test_unknown_field_in_yaml_file_names_field_and_file(tmp_path):
    p = tmp_path / "typo.yaml"
    p.write_text("world:\n  num_adversary: 3\n")
    with pytest.raises(ConfigError) as ei:
        load_scenario(p)
    assert "world.num_adversary" in str(ei.value)
    assert str(p) in str(ei.value)


def test_a_typo_in_a_scenario_file_is_answered_with_the_close_names_as_a_set_is():
    assert "did you mean 'sensing.bearing_noise_std'?" in _error({"sensing": {"bearing_noise_stdd": 0.2}})
    assert "did you mean 'world.num_adversaries'?" in _error({"world": {"num_adversary": 3}})
    assert "did you mean 'sensing.bearing_noise_std'?" in _error({"world": {"bearing_noise_std": 0.2}})  # elsewhere
    assert "did you mean" not in _error({"world": {"zzz": 1}})


def test_config_error_is_a_value_error():
    assert issubclass(ConfigError, ValueError)


@pytest.mark.parametrize(
    "data, field",
    [
        ({"world": {"num_adversaries": "two"}}, "world.num_adversaries"),
        ({"world": {"num_adversaries": 2.5}}, "world.num_adversaries"),
        ({"world": {"step_length": "long"}}, "world.step_length"),
        ({"sensing": {"frame": "mirrored"}}, "sensing.frame"),
        ({"reward": {"mode": "teams"}}, "reward.mode"),
        ({"world": {"jammers": [{"position": "here", "facing": 0.0}]}}, "world.jammers.0.position"),
        ({"world": 3}, "world"),
    ],
)
def test_wrong_type_is_rejected_and_named(data, field):
    msg = _error(data)
    assert f"'{field}'" in msg


@pytest.mark.parametrize(
    "data",
    [
        {"world": {"num_adversaries": "2"}},
        {"world": {"num_adversaries": True}},
        {"world": {"repeat_prob": True}},
    ],
)
def test_numbers_are_strict(data):
    # BUG (config.py): `_Strict` says 'strict numbers: "1" is not an int', but model_config does
    # not enable strict mode, so a string "2" is coerced to 2 and a YAML `true` to 1 / 1.0
    # (num_adversaries: true silently becomes M=1).
    with pytest.raises(ConfigError):
        from_dict(data)


@pytest.mark.parametrize(
    "data, field",
    [
        ({"sensing": {"bearing_noise_std": -0.1}}, "sensing.bearing_noise_std"),
        ({"sensing": {"bearing_noise_std": float("nan")}}, "sensing.bearing_noise_std"),
        ({"beam": {"beamwidth_deg": 0}}, "beam.beamwidth_deg"),
        ({"beam": {"beamwidth_deg": 181}}, "beam.beamwidth_deg"),
        ({"beam": {"beamwidth_deg": -30}}, "beam.beamwidth_deg"),
        ({"beam": {"max_slew_deg": 0}}, "beam.max_slew_deg"),
        ({"world": {"jammers": []}}, "world.jammers"),
        ({"world": {"num_adversaries": 0}}, "world.num_adversaries"),
        ({"world": {"num_adversaries": -1}}, "world.num_adversaries"),
        ({"world": {"repeat_prob": 1.5}}, "world.repeat_prob"),
        ({"world": {"follower_aim_prob": -0.01}}, "world.follower_aim_prob"),
        ({"world": {"step_length": 0}}, "world.step_length"),
        ({"world": {"episode_steps": 0}}, "world.episode_steps"),
        ({"world": {"region_size": 0}}, "world.region_size"),
        ({"filter": {"num_particles": 0}}, "filter.num_particles"),
        ({"policy": {"actor_hidden": []}}, "policy.actor_hidden"),
        ({"policy": {"actor_hidden": [128, 0]}}, "policy.actor_hidden"),
    ],
)
def test_out_of_range_is_rejected_and_named(data, field):
    msg = _error(data)
    assert f"'{field}'" in msg


def test_out_of_range_message_shows_the_offending_value():
    msg = _error({"sensing": {"bearing_noise_std": -0.25}})
    assert "-0.25" in msg


@pytest.mark.parametrize("bw", [180, 180.0, 1e-6, 15, 45])
def test_beamwidth_limits_inclusive_of_180(bw):
    cfg = from_dict({"beam": {"beamwidth_deg": bw}})
    assert cfg.beam.beamwidth_deg == bw
    assert cfg.beam.half_width == pytest.approx(math.radians(bw) / 2)


def test_boundary_values_accepted():
    cfg = from_dict(
        {
            "sensing": {"bearing_noise_std": 0.0},
            "world": {"num_adversaries": 1, "repeat_prob": 1.0, "follower_aim_prob": 0.0,
                      "jammers": [{"position": [0, 0], "facing": 0.0}]},
        }
    )
    assert cfg.num_jammers == 1 and cfg.num_adversaries == 1
    assert cfg.sensing.bearing_noise_std == 0.0


def test_start_outside_region_is_rejected():
    msg = _error({"world": {"leader_start": [150.0, 50.0]}})
    assert "leader_start" in msg
    msg = _error({"world": {"region_size": 30.0}})  # default starts (50, 60) no longer fit
    assert "leader_start" in msg


def test_several_errors_are_all_reported():
    msg = _error({"world": {"num_adversaries": 0, "step_length": -1}, "beam": {"beamwidth_deg": 0}})
    for field in ("world.num_adversaries", "world.step_length", "beam.beamwidth_deg"):
        assert field in msg


# --------------------------------------------------------------------------------------------
# files
# --------------------------------------------------------------------------------------------
def test_malformed_yaml_file(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("world: [unclosed\n  num_adversaries: 2\n")
    with pytest.raises(ConfigError) as ei:
        load_scenario(p)
    assert "not valid YAML" in str(ei.value)
    assert str(p) in str(ei.value)


@pytest.mark.parametrize("text, kind", [("- a\n- b\n", "list"), ("42\n", "int"), ("just a string\n", "str")])
def test_non_mapping_yaml_file(tmp_path, text, kind):
    p = tmp_path / "list.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as ei:
        load_scenario(p)
    assert "expected a mapping" in str(ei.value)
    assert kind in str(ei.value)


@pytest.mark.parametrize("text", ["[]\n", "false\n", "0\n"])
def test_falsy_non_mapping_yaml_file(tmp_path, text):
    # BUG (config.load_scenario): `yaml.safe_load(text) or {}` turns a falsy non-mapping document
    # ([], false, 0, "") into {} and silently loads the defaults instead of "expected a mapping".
    # Only a missing / empty document (None) should mean "all defaults".
    p = tmp_path / "falsy.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match="expected a mapping"):
        load_scenario(p)


def test_from_dict_rejects_non_mapping():
    with pytest.raises(ConfigError, match="expected a mapping"):
        from_dict([1, 2])  # type: ignore[arg-type]


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_scenario(tmp_path / "nope.yaml")


def test_empty_yaml_file_gives_defaults_named_after_the_file(tmp_path):
    p = tmp_path / "empty_scenario.yaml"
    p.write_text("# nothing here\n")
    cfg = load_scenario(p)
    assert cfg.name == "empty_scenario"
    assert cfg.world == load_scenario("paper_2v2").world


def test_unknown_preset_lists_presets():
    with pytest.raises(ConfigError) as ei:
        load_scenario("paper_9v9")
    msg = str(ei.value)
    assert "paper_9v9" in msg
    for name in PRESETS:
        assert name in msg


# --------------------------------------------------------------------------------------------
# overrides
# --------------------------------------------------------------------------------------------
def test_load_scenario_with_dotted_override():
    base = load_scenario("paper_2v2")
    cfg = load_scenario("paper_2v2", overrides={"sensing.bearing_noise_std": 0.2})
    assert cfg.sensing.bearing_noise_std == 0.2
    assert cfg.sensing.frame == base.sensing.frame
    assert cfg.world == base.world and cfg.beam == base.beam and cfg.name == base.name


def test_override_keeps_preset_values():
    cfg = load_scenario("paper_2v4", overrides={"beam.beamwidth_deg": 15, "world.repeat_prob": 0.8})
    assert cfg.num_adversaries == 4  # from the preset
    assert cfg.beam.beamwidth_deg == 15.0 and cfg.world.repeat_prob == 0.8
    assert cfg.world.turn_angle_deg == 10.0  # sibling of an overridden key untouched


def test_override_of_a_preset_key_and_nested_dict_override():
    cfg = load_scenario("paper_2v2_beam45", overrides={"beam": {"max_slew_deg": 5.0}})
    assert cfg.beam.beamwidth_deg == 45.0  # merged, not replaced
    assert cfg.beam.max_slew_deg == 5.0


def test_override_of_a_list_replaces_it():
    jam = [{"position": [10.0, 10.0], "facing": 0.5}]
    cfg = load_scenario("paper_2v2", overrides={"world.jammers": jam})
    assert cfg.num_jammers == 1
    assert cfg.world.jammers[0].position == (10.0, 10.0) and cfg.world.jammers[0].facing == 0.5


def test_invalid_override_is_a_config_error_naming_the_field():
    with pytest.raises(ConfigError, match="sensing.bearing_noise_std"):
        load_scenario("paper_2v2", overrides={"sensing.bearing_noise_std": -1.0})
    with pytest.raises(ConfigError, match="sensing.bearing_noise_sd"):
        load_scenario("paper_2v2", overrides={"sensing.bearing_noise_sd": 0.2})


def test_a_set_error_names_the_set_and_close_field_names_not_the_preset_file(capsys):
    """jam config --set world.foo=1 once said 'invalid scenario configuration (.../presets/paper_2v2.yaml):
    field world.foo: Extra inputs are not permitted', as if the preset were wrong."""
    from jam_training.cli import main

    for item, expected in [
            ("world.foo=1", "unknown field 'world.foo' (from --set); the fields of 'world': region_size, jammers"),
            ("sensing.bearing_noise_sd=0.2", "unknown field 'sensing.bearing_noise_sd' (from --set); did you mean "
                                             "'sensing.bearing_noise_std'?"),
            ("bearing_noise_std=0.2", "did you mean 'sensing.bearing_noise_std'?"),  # the same name, elsewhere
            ("world.jammers.0.facing=1", "field 'world.jammers' (from --set) is a list: --set sets it whole, as a "
                                         "YAML list, not an item of it; e.g. --set 'world.jammers=[{position: "),
            ("world.region_size=-1", "invalid --set value: field 'world.region_size': Input should be greater"),
            ("world.jammers=5", "invalid --set value: field 'world.jammers': Input should be a valid list")]:
        assert main(["config", "--set", item]) == 2, item
        err = capsys.readouterr().err
        assert expected in err, (item, err)
        assert "presets" not in err and "paper_2v2.yaml" not in err, err
    jammers = "[{position: [10, 10], facing: 0.5}]"  # the whole list, as the message says, works
    assert main(["config", "--set", f"world.jammers={jammers}"]) == 0
    assert yaml.safe_load(capsys.readouterr().out)["world"]["jammers"] == [{"position": [10.0, 10.0], "facing": 0.5}]


def test_an_override_error_from_python_names_the_overrides_not_set():
    """The third walkthrough: load_scenario(name, overrides) from Python blamed a bad field on --set."""
    for overrides, expected in [({"world.foo": 1}, "unknown field 'world.foo' (from overrides)"),
                                ({"world.region_size": -1}, "invalid overrides value: field 'world.region_size'")]:
        with pytest.raises(ConfigError) as err:
            load_scenario("paper_2v2", overrides)
        assert expected in str(err.value) and "--set" not in str(err.value), str(err.value)


def test_a_node_s_override_error_names_its_overrides_parameter_not_set():
    for overrides, expected in [({"world.foo": 1}, "unknown field 'world.foo' (from parameter 'overrides')"),
                                ({"world.region_size": -1}, "invalid parameter 'overrides' value: field 'world.region_size'")]:
        with pytest.raises(ConfigError) as err:
            load_scenario("paper_2v2", overrides, override_source="parameter 'overrides'")
        assert expected in str(err.value) and "--set" not in str(err.value), str(err.value)


def test_an_error_of_the_file_itself_still_names_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("world: {region_size: -1}\n")
    with pytest.raises(ConfigError, match=r"invalid scenario configuration \(.*bad.yaml\): field 'world.region_size'"):
        load_scenario(bad, {"beam.beamwidth_deg": 20})
    with pytest.raises(ConfigError, match="unknown field 'world.num_adversary' \\(from override\\); did you mean "
                                          "'world.num_adversaries'"):
        load_scenario("paper_2v2").with_overrides({"world.num_adversary": 3})


def test_with_overrides_is_a_copy():
    base = load_scenario("paper_2v3")
    cfg = base.with_overrides({"world.follower_aim_prob": 0.5, "reward.mode": "team", "name": "x"})
    assert cfg.world.follower_aim_prob == 0.5 and cfg.reward.mode == "team" and cfg.name == "x"
    assert cfg.num_adversaries == 3
    assert base.world.follower_aim_prob == 0.05 and base.reward.mode == "individual"
    assert base.with_overrides({}) == base
    with pytest.raises(ConfigError, match="world.num_adversary"):
        base.with_overrides({"world.num_adversary": 3})


# --------------------------------------------------------------------------------------------
# YAML round trip
# --------------------------------------------------------------------------------------------
def _custom() -> ScenarioConfig:
    return from_dict(
        {
            "name": "custom",
            "world": {
                "jammers": [
                    {"position": [0.0, 0.0], "facing": math.pi / 4},
                    {"position": [100.0, 100.0], "facing": -3 * math.pi / 4},
                    {"position": [50.0, 0.0], "facing": math.pi / 2},
                ],
                "num_adversaries": 3,
                "turn_angle_deg": 12.5,
                "repeat_prob": 0.3,
            },
            "beam": {"beamwidth_deg": 20.0, "max_slew_deg": 5.0},
            "sensing": {"bearing_noise_std": 0.123456789012345, "frame": "mirror"},
            "reward": {"mode": "team"},
            "filter": {"resampling": "systematic", "encoding": "cossin"},
            "policy": {"actor_hidden": [64, 32, 16]},
            "training": {"gae_lambda": 0.9},
        }
    )


@pytest.mark.parametrize("name", PRESETS + ["custom"])
def test_yaml_round_trip(name, tmp_path):
    cfg = _custom() if name == "custom" else load_scenario(name)
    text = cfg.to_yaml()
    again = from_dict(yaml.safe_load(text))
    assert again == cfg
    p = tmp_path / "round.yaml"
    p.write_text(text)
    assert load_scenario(p) == cfg
    assert again.to_yaml() == text


def test_followers_that_would_start_below_the_region_are_refused():
    """The fourth walkthrough: follower_start (40, 5) with 4 adversaries was accepted, and the world
    clipped followers 2 and 3 (y = -5, -15) onto the edge, one on top of the other."""
    with pytest.raises(ConfigError, match=r"follower 3 would start at y = -15, below the region: with 4 adversaries, "
                                          r"follower_start y >= 20"):
        load_scenario("paper_2v2", {"world.num_adversaries": 4, "world.follower_start": [40, 5]})
    cfg = load_scenario("paper_2v2", {"world.num_adversaries": 4, "world.follower_start": [40, 20]})  # y 20, 10, 0
    assert cfg.world.num_adversaries == 4
