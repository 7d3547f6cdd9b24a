"""The `jam` command line, in-process and as the executable colcon installed."""
import json
import subprocess
from pathlib import Path

import pytest

from jam_training.cli import main
from rosutil import executable, ros_env


def test_help_lists_subcommands(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for cmd in ("presets", "config", "sim", "demo", "bench"):
        assert cmd in out


def test_sim_json_is_exactly_one_object(capsys):
    assert main(["sim", "--episodes", "2", "--envs", "2", "--json", "--set", "world.episode_steps=20"]) == 0
    out = capsys.readouterr().out.strip()
    result = json.loads(out)  # the whole of stdout is one JSON object
    assert set(result) >= {"leader_jammed_pct", "follower_jammed_pct", "all_jammed_pct", "mean_episode_reward"}
    assert result["steps"] == 40 and result["episodes"] == 2


def test_sim_acts_with_a_given_policy_and_refuses_one_of_another_scenario(capsys):
    """jam sim --policy: the shipped default jams far more than the untrained actor on the same episodes."""
    from jam_agent.policies import default_policy_path

    short = ["--episodes", "4", "--envs", "4", "--json", "--deterministic", "--set", "world.episode_steps=60"]
    assert main(["sim", *short]) == 0
    untrained = json.loads(capsys.readouterr().out)
    assert main(["sim", *short, "--policy", str(default_policy_path())]) == 0
    trained = json.loads(capsys.readouterr().out)
    assert trained["policy"].startswith(str(default_policy_path())) and "untrained" in untrained["policy"]
    assert trained["all_jammed_pct"] > 80 > untrained["all_jammed_pct"] + 30
    assert main(["sim", *short, "--policy", str(default_policy_path("paper_2v3"))]) == 2
    assert "trained for 3 adversaries, scenario has 2" in capsys.readouterr().err
    # by default as an agent acts: the shipped default recommends its mean, the untrained actor samples
    brief = ["--episodes", "1", "--envs", "1", "--json", "--set", "world.episode_steps=5"]
    for extra, deterministic in ([], True), (["--action-mode", "stochastic"], False):
        assert main(["sim", *brief, *extra, "--policy", str(default_policy_path())]) == 0
        assert json.loads(capsys.readouterr().out)["deterministic"] is deterministic
    assert main(["sim", *brief]) == 0
    assert json.loads(capsys.readouterr().out)["deterministic"] is False


def test_bad_override_names_the_field(capsys):
    assert main(["sim", "--set", "sensing.bearing_noise_std=-1", "--json"]) == 2
    err = capsys.readouterr().err
    assert "sensing.bearing_noise_std" in err


def test_bad_set_syntax_and_unknown_preset(capsys):
    assert main(["config", "--set", "novalue"]) == 2
    assert "FIELD=VALUE" in capsys.readouterr().err
    assert main(["config", "--scenario", "no_such_preset"]) == 2
    assert "paper_2v2" in capsys.readouterr().err


def test_config_prints_yaml_with_override(capsys):
    assert main(["config", "--scenario", "paper_2v3", "--set", "beam.beamwidth_deg=45"]) == 0
    out = capsys.readouterr().out
    assert "num_adversaries: 3" in out and "beamwidth_deg: 45" in out


class _Planned(Exception):
    """Raised where a command would start its nodes: the plan, and no process."""


@pytest.mark.parametrize("argv, expected", [
    (["eval", "--live", "--noise", "0.2", "--recipe", "best", "--episodes", "1"],
     {"sensing.bearing_noise_std": 0.2, "training.recipe": "best"}),
    (["eval", "--live", "--noise", "1e-5", "--episodes", "1"], {"sensing.bearing_noise_std": 1e-5}),
    (["up", "--scenario", "paper_2v3", "--recipe", "best", "--set", "beam.beamwidth_deg=45", "--episodes", "1"],
     {"num_adversaries": 3, "beam.beamwidth_deg": 45, "training.recipe": "best"}),
    (["loop", "--set", "sensing.bearing_noise_std=0.05", "--iterations", "1", "--episodes", "1"],
     {"sensing.bearing_noise_std": 0.05}),
    (["bench", "ros", "--quick", "--recipe", "best", "--set", "sensing.bearing_noise_std=0.3"],
     {"sensing.bearing_noise_std": 0.3, "training.recipe": "best"}),
])
def test_every_node_is_configured_as_the_command_is(argv, expected, monkeypatch, tmp_path):
    """jam eval --live / up / loop: each node builds from its parameters the very configuration the
    command uses (--noise and --recipe included), not the scenario's defaults. A command stopped
    there leaves no empty run directory in the temporary directory."""
    import tempfile

    from jam_sim.config import load_scenario, parse_overrides
    from jam_training.live import launcher, loop

    planned, system_plan = [], launcher.system_plan

    def plan_then_stop(cfg, scenario, overrides, *args, **kwargs):
        planned.append((cfg, system_plan(cfg, scenario, overrides, *args, **kwargs)))
        raise _Planned

    monkeypatch.setattr(launcher, "system_plan", plan_then_stop)
    monkeypatch.setattr(loop, "system_plan", plan_then_stop)
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    with pytest.raises(_Planned):
        main(argv + (["--out", str(tmp_path / "out")] if argv[0] == "loop" else []))
    assert [p.name for p in scratch.iterdir() if p.name.startswith("jam_")] == []  # torch may leave its caches
    (cfg, plan), = planned
    configured = [s for s in plan if "overrides" in s.parameters]
    assert {s.executable for s in configured} == {"agent", "simulator"}
    for spec in configured:
        overrides = parse_overrides(spec.parameters["overrides"])
        assert load_scenario(spec.parameters["scenario"], overrides) == cfg, spec.name
    for field, value in expected.items():  # and that configuration is the one asked for
        obj = cfg
        for part in field.split("."):
            obj = getattr(obj, part)
        assert obj == value, field


@pytest.mark.parametrize("columns", [44, 30, 24])
def test_the_table_never_cuts_or_blanks_a_name_or_a_value(columns, monkeypatch, capsys):
    """jam up's summary with a long bag path in a narrow terminal: rich's own layout cut names to
    'restarts.root.re…', or left the values blank. Names stay whole while the values keep 12 columns
    (44 here); narrower, both fold, and every character of both is still there."""
    from jam_training.console import emit
    monkeypatch.setenv("COLUMNS", str(columns))
    result = {"episodes": 2, "missed_commands": [0, 3], "bags": ["/tmp/" + "x" * 90 + "/bag"],
              "restarts": {"root.recorder": 0, "jammer_1.agent": 1}}
    emit(result, as_json=False, title="jam up")
    lines = capsys.readouterr().out.splitlines()
    assert max(len(line) for line in lines) <= columns
    cells = [line.split("│")[1:3] for line in lines if line.count("│") == 3]
    names = ["episodes", "missed_commands", "bags", "restarts.root.recorder", "restarts.jammer_1.agent"]
    values = ["2", "[0, 3]", str(result["bags"]), "0", "1"]
    assert "".join(name.strip() for name, _ in cells) == "".join(names)
    assert "".join(value.strip() for _, value in cells) == "".join(values)
    if columns >= 44:
        assert [name.strip() for name, _ in cells if name.strip()] == names


def test_bench_refuses_settings_it_would_ignore(capsys):
    assert main(["bench", "sweep", "--set", "sensing.bearing_noise_std=0.3"]) != 0
    assert "--set and --recipe do not apply" in capsys.readouterr().err
    assert main(["bench", "core", "--quick", "--envs", "8"]) == 2  # --envs sizes bench env only
    assert "--envs is for jam bench env" in capsys.readouterr().err


def test_bench_core_quick_json(capsys):
    assert main(["bench", "core", "--quick", "--json", "--set", "filter.num_particles=50"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["particle_steps_per_s"] > 0 and result["peak_rss_mb"] > 0
    assert set(result["env_steps_per_s"]) == {"1", "64", "256"}


@pytest.mark.ros
def test_installed_executables_resolve_through_the_ament_index():
    jam = executable("jam_training", "jam")
    out = subprocess.run([jam, "presets"], env=ros_env(), capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "paper_2v2" in out.stdout.split()
    for pkg, exe in (("jam_sim", "simulator"), ("jam_agent", "agent"), ("jam_bag", "recorder"),
                     ("jam_bag", "player")):
        executable(pkg, exe)
    from ament_index_python.packages import get_package_share_directory
    from pathlib import Path
    share = Path(get_package_share_directory("jam_sim"))
    assert (share / "presets" / "paper_2v2.yaml").exists()
    assert (Path(get_package_share_directory("jam_interfaces")) / "msg" / "Bearings.msg").exists()


@pytest.mark.ray
def test_sweep_command_runs_a_tiny_grid(tmp_path, capsys):
    args = ["sweep", "--strategies", "fixed,random", "--seeds", "0,1", "--episodes", "1", "--eval-episodes", "1",
            "--results", str(tmp_path), "--json", "--workers", "2"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert {r["strategy"] for r in out["evaluations"]} == {"fixed", "random"} and out["failures"] == []
    assert (tmp_path / "paper_2v2" / "fixed" / "eval.json").exists()
    assert main(["sweep", "--strategies", "bogus", "--results", str(tmp_path)]) == 2
    assert main(["sweep", "--seeds", "a,b", "--results", str(tmp_path)]) == 2
    assert main(["sweep", "--place", "nonsense", "--results", str(tmp_path)]) == 2
    assert main(["sweep", "--workers", "0", "--results", str(tmp_path)]) == 2
    capsys.readouterr()
    # the cells' directories do not name --set: the evaluations made without it are not taken for, or
    # replaced by, ones with it
    assert main(args + ["--set", "sensing.bearing_noise_std=0.2"]) == 2
    assert "give --results another directory" in capsys.readouterr().err
    assert main(args[:-2] + ["--set", "training.recipe=best"]) == 2
    assert "--recipe, not --set training.recipe" in capsys.readouterr().err


def test_sweep_and_ablate_dry_runs_list_what_is_left_and_start_nothing(capsys, tmp_path):
    assert main(["sweep", "--scenarios", "paper_2v2", "--strategies", "mappo,heuristic", "--seeds", "0,1",
                 "--episodes", "50", "--results", str(tmp_path / "runs"), "--dry-run", "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["train"] == ["paper_2v2/mappo/seed0", "paper_2v2/mappo/seed1"]
    assert plan["evaluate"] == ["paper_2v2/mappo/eval_mappo.json", "paper_2v2/heuristic/eval.json"]
    assert main(["ablate", "--rows", "best_recipe", "--seeds", "0", "--results", str(tmp_path / "abl"),
                 "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "1 training run(s) of 5000 episodes to do" in out and "train    best_recipe/seed0" in out
    assert not (tmp_path / "runs").exists() and not (tmp_path / "abl").exists()
    # a mistyped row is an error that names it, not an empty selection with nothing to do
    assert main(["ablate", "--rows", "best_recipe,best_recipee", "--results", str(tmp_path / "abl"), "--dry-run"]) == 2
    assert "unknown ablation rows ['best_recipee']" in capsys.readouterr().err
    assert main(["ablate", "--workers", "0", "--results", str(tmp_path / "abl"), "--dry-run"]) == 2


@pytest.mark.parametrize("flags", [["--seeds", "2"], ["--workers", "2"], ["--address", "auto"],
                                   ["--strategy", "heuristic"]])
def test_live_evaluation_refuses_what_it_would_ignore(flags, capsys):
    """--live runs evaluation set 0 in this machine's ROS nodes, with a policy: it starts nothing when
    asked for more seeds, Ray or a strategy."""
    assert main(["eval", "--live", "--episodes", "1", *flags]) == 2
    assert f"not {flags[0]}" in capsys.readouterr().err


def test_eval_at_another_noise_acts_with_the_policies_trained_at_it(capsys):
    """--noise p: the default policies are the sweep's p_m-p cell's (committed runs), not those trained
    at the scenario's own p_m; paths are absolute, as Ray workers elsewhere need them."""
    assert main(["eval", "--strategy", "mappo_det", "--recipe", "best", "--noise", "0.2", "--seeds", "1",
                 "--episodes", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    (policy,), = result["policies"]
    assert result["bearing_noise_std"] == 0.2 and policy.startswith("/")
    assert policy.endswith("results/runs/paper_2v2_pm0.2/mappo_best/seed0/policy.safetensors")
    # the scenario's own p_m, given as --noise: the runs trained at it (the sweep saves them without _pm)
    assert main(["eval", "--strategy", "mappo_det", "--recipe", "best", "--noise", "0.1", "--seeds", "1",
                 "--episodes", "1", "--json"]) == 0
    (policy,), = json.loads(capsys.readouterr().out)["policies"]
    assert policy.endswith("results/runs/paper_2v2/mappo_best/seed0/policy.safetensors")


def test_eval_records_the_overrides_it_ran_under(capsys):
    """A saved jam eval result says what --set it ran under, as a sweep's evaluation does: 40-step
    episodes cannot pass for the scenario's 400."""
    short = ["eval", "--strategy", "heuristic", "--seeds", "1", "--episodes", "1", "--set", "world.episode_steps=20"]
    assert main([*short, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["overrides"] == {"world.episode_steps": 20}
    assert main(short) == 0
    assert "world.episode_steps=20" in capsys.readouterr().out


@pytest.mark.parametrize("held, form", [((0, 1), "2"), ((0, 2), "0,2"), ((3,), "3,")])
def test_eval_of_a_root_of_too_few_seed_runs_names_them_and_the_seeds_that_evaluate_them(held, form, tmp_path, capsys):
    """--policy DIR of seed<k>/ runs, fewer than the 4 seeds of the default: the refusal names the runs
    it found and the --seeds that evaluates them (the walkthrough's said only how many there were);
    that --seeds does. A count takes the first runs found, so runs that are not seed0..seed<n-1> get the list."""
    committed = Path(__file__).resolve().parents[1] / "results/runs/paper_2v2/mappo"
    for k in held:
        (tmp_path / f"seed{k}").mkdir()
        (tmp_path / f"seed{k}" / "policy.safetensors").write_bytes((committed / f"seed{k}/policy.safetensors").read_bytes())
    short = ["eval", "--policy", str(tmp_path), "--episodes", "1", "--set", "world.episode_steps=20"]
    names, them = ", ".join(f"seed{k}" for k in held), "them" if len(held) > 1 else "it"
    assert main(short) == 2
    assert (f"4 seeds asked, {len(held)} trained 'mappo' run(s) under {tmp_path} ({names}): evaluate {them} "
            f"with --seeds {form}") in capsys.readouterr().err
    assert main([*short, "--seeds", "0,1,2"]) == 2  # a list naming a run it does not hold
    assert f"({names}): evaluate {them} with --seeds {form}" in capsys.readouterr().err
    assert main([*short, "--seeds", "2"]) == (0 if form == "2" else 2)  # a count is seeds 0..n-1, not any 2 runs
    capsys.readouterr()
    assert main([*short, "--seeds", form, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["seed_ids"] == list(held)
    assert [Path(f).parent.name for (f,) in result["policies"]] == [f"seed{k}" for k in held]
    # a run directory is one run: --seeds 1, or its file on every evaluation seed set
    one = tmp_path / f"seed{held[0]}"
    assert main(["eval", "--policy", str(one), "--episodes", "1"]) == 2
    assert f"evaluate it with --seeds 1, or its policy file on 4 evaluation seed sets with --policy " \
           f"{one / 'policy.safetensors'}" in capsys.readouterr().err


def test_bench_train_refuses_a_recipe_as_it_times_both(capsys):
    assert main(["bench", "train", "--quick", "--recipe", "best"]) == 2
    assert "times both recipes" in capsys.readouterr().err


def test_report_json_is_one_object_naming_the_page(tmp_path, capsys):
    import shutil

    saved = tmp_path / "runs" / "paper_2v2" / "heuristic"  # one evaluation: a page with nothing is refused
    saved.mkdir(parents=True)
    shutil.copy(Path(__file__).resolve().parents[1] / "results/runs/paper_2v2/heuristic/eval.json", saved)
    assert main(["report", "--results", str(tmp_path / "runs"), "--docs", str(tmp_path / "docs"), "--long-runs",
                 str(tmp_path / "long"), "--ablation", str(tmp_path / "abl"), "--json"]) == 0
    # no best-recipe evaluation: no targets (tests/test_report_own_runs.py checks the rows)
    assert json.loads(capsys.readouterr().out) == {"page": str(tmp_path / "docs" / "results.md"), "targets": [],
                                                   "evaluations": 1}


@pytest.mark.parametrize("command", [["eval", "--episodes", "1", "--policy"], ["ship", "--episodes", "1", "--policy"],
                                     ["up", "--episodes", "1", "--policy"]])
def test_a_policy_of_another_scenario_is_one_clear_error(command, capsys, tmp_path):
    """A 2v3 policy given for the default 2v2 scenario: the reason on one line, not a traceback."""
    from pathlib import Path

    policy = Path(__file__).resolve().parents[1] / "results/runs/paper_2v3/mappo_best/seed0/policy.safetensors"
    assert main([*command, str(policy), *(["--out", str(tmp_path / "x")] if command[0] == "ship" else [])]) == 2
    err = capsys.readouterr().err
    assert "trained for 3 adversaries, scenario has 2" in err
    assert "warning" not in err  # jam eval warned it was used outside its training scenario, then refused it


def test_eval_refuses_a_corrupt_policy_before_it_starts_evaluating(capsys, tmp_path):
    """Bit-flipped weights: refused by name before the progress bar (it was found part-way)."""
    from jam_agent.policies import default_policy_path

    data = bytearray(default_policy_path().read_bytes())
    data[-100] ^= 0xFF  # inside the tensors, past the header
    (tmp_path / "flip.safetensors").write_bytes(bytes(data))
    assert main(["eval", "--policy", str(tmp_path / "flip.safetensors"), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert "do not match the recorded version" in err and "%|" not in err, err


@pytest.mark.parametrize("flag, says", [("--policy", "no such checkpoint file"),
                                        ("--record", "output directory already exists and is not empty")])
def test_jam_up_refuses_what_a_node_would_refuse_before_starting_anything(flag, says, monkeypatch, capsys, tmp_path):
    """A policy file that is not there, or a bag directory that is not empty: exit 2 at once, as jam
    swap does (it started every process and failed seconds later with exit 1)."""
    from jam_training.live import launcher

    def started(*args, **kwargs):
        raise AssertionError("jam up planned a system")

    monkeypatch.setattr(launcher, "system_plan", started)
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "metadata.yaml").write_text("{}")
    value = str(tmp_path / ("nope.safetensors" if flag == "--policy" else "bag"))
    assert main(["up", "--episodes", "1", flag, value]) == 2
    assert says in capsys.readouterr().err


def test_every_flag_of_every_subcommand_says_what_it_is_for():
    """`jam <command> --help` explains each flag (the walkthrough found --seed, --json and others bare)."""
    import argparse

    from jam_training.cli import build_parser

    def bare(parser, path):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    yield from bare(sub, f"{path} {name}")
            elif not action.help and action.dest != "help":
                yield f"{path} {'/'.join(action.option_strings) or action.dest}"

    assert list(bare(build_parser(), "jam")) == []


@pytest.mark.parametrize("flags, mode", [([], "auto"), (["--action-mode", "stochastic"], "stochastic"),
                                         (["--deterministic"], "deterministic")])
def test_jam_up_gives_its_agents_the_action_mode_asked_for(flags, mode, monkeypatch, tmp_path):
    """jam up --action-mode stochastic: the agents sample, which recording episodes to train on needs
    (the shipped defaults act deterministically on auto); --deterministic is its shorthand."""
    from jam_training.live import launcher

    planned, system_plan = [], launcher.system_plan

    def plan_then_stop(*args, **kwargs):
        planned.extend(system_plan(*args, **kwargs))
        raise _Planned

    monkeypatch.setattr(launcher, "system_plan", plan_then_stop)
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path / "ros_log"))
    with pytest.raises(_Planned):
        main(["up", "--episodes", "1", *flags])
    assert [s.parameters["action_mode"] for s in planned if s.executable == "agent"] == [mode, mode]
    # no --log-dir: the run's logs go beside ROS 2's (they went to /tmp/jam_up_* and stayed there)
    stats = Path(next(s for s in planned if s.executable == "agent").parameters["stats_path"])
    assert stats.parent.parent == tmp_path / "ros_log" and stats.parent.name.startswith("jam_up_")
    assert list((tmp_path / "ros_log").iterdir()) == []  # stopped before anything started: nothing left


def test_eval_seeds_are_a_count_or_a_list_as_in_sweep(capsys):
    """jam eval --seeds 2 evaluates seeds 0 and 1; --seeds 1,3 those two (jam sweep's form, which eval refused)."""
    short = ["eval", "--strategy", "fixed", "--episodes", "1", "--set", "world.episode_steps=20", "--json"]
    assert main([*short, "--seeds", "2"]) == 0
    assert json.loads(capsys.readouterr().out)["seed_ids"] == [0, 1]
    assert main([*short, "--seeds", "1,3"]) == 0
    assert json.loads(capsys.readouterr().out)["seed_ids"] == [1, 3]
    with pytest.raises(SystemExit):
        main([*short, "--seeds", "one"])
    assert "a count or comma-separated seeds" in capsys.readouterr().err


@pytest.mark.parametrize("argv, says", [
    (["sim", "--seed", "-1"], "--seed must be in [0, "),
    (["sim", "--seed", "99999999999"], "--seed must be in [0, "),
    (["up", "--episodes", "1", "--rate", "0"], "--rate must be > 0"),
    (["train", "--out", "{file}"], "is a file, not a directory"),
    (["train", "--out", "{bag}"], "holds what no training run writes (metadata.yaml"),
    (["loop", "--out", "{bag}"], "is not empty: each loop writes its own bags and policies"),
    (["report", "--results", "{nothing}"], "no such directory of runs"),
    (["swap", "--policy", "{file}", "--agents", "-1"], "--agents must be >= 0"),
    (["eval", "--strategy", "fixed", "--seeds", "1,-2"], "--seeds must be seeds >= 0"),
    (["eval", "--strategy", "fixed", "--seeds", ","], "--seeds must be seeds >= 0"),
    (["sweep", "--seeds", "-1", "--dry-run"], "--seeds must be seeds >= 0"),
    # --noise named as given (the walkthrough's jam eval --noise -1 was told to fix --set; sweep planned a pm-1 cell)
    (["eval", "--strategy", "fixed", "--noise", "-1"], "invalid --noise value: field 'sensing.bearing_noise_std': "
                                                       "Input should be greater than or equal to 0"),
    (["sweep", "--noise", "0.2,-1", "--dry-run"], "invalid --noise value: field 'sensing.bearing_noise_std'"),
])
def test_arguments_that_cannot_work_are_refused_before_anything_runs(argv, says, tmp_path, monkeypatch, capsys):
    """The second walkthrough's tracebacks and late refusals (numpy on a negative seed, FileExistsError,
    a traceback after the nodes started, a run trained into a bag): exit 2 with the reason, at once."""
    from jam_training.live import hosts, launcher, loop

    # loop and hosts bind system_plan at import: patched only on launcher, a first import of theirs
    # during this test would keep the failing stand-in for every later test in the process
    for module in (launcher, loop, hosts):
        monkeypatch.setattr(module, "system_plan", lambda *a, **k: pytest.fail("a system was planned"))
    (tmp_path / "file").write_text("x")
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "metadata.yaml").write_text("{}")
    paths = {"file": tmp_path / "file", "bag": tmp_path / "bag", "nothing": tmp_path / "nothing"}
    assert main([a.format(**paths) for a in argv]) == 2
    assert says in capsys.readouterr().err


def test_report_long_runs_and_ablation_given_empty_mean_none_not_the_checkouts(monkeypatch, capsys):
    """jam report over the checkout's runs takes the checkout's ablation tables and long runs unless
    told otherwise; `--ablation` alone and `--long-runs ""` say none (the latter fell back to them)."""
    import jam_training.experiments.report as report

    asked = {}

    def fake_write_report(results, docs, tables, long_runs):
        asked.update(tables=list(tables), long_runs=long_runs)
        return docs / "results.md"

    monkeypatch.setattr(report, "write_report", fake_write_report)
    assert main(["report", "--json"]) == 0
    assert asked["tables"] and asked["long_runs"] is not None  # the checkout's, with the checkout's runs
    assert main(["report", "--json", "--ablation", "--long-runs", ""]) == 0
    assert asked == {"tables": [], "long_runs": None}
    capsys.readouterr()


def test_jam_up_says_on_its_console_when_the_agents_will_act_untrained(tmp_path, monkeypatch, capsys):
    """The fourth walkthrough: `jam up --scenario my3v2.yaml` (no policy is shipped for it) said so
    only in the agents' logs; its summary just named the version untrained-seed0."""
    from jam_training.live import launcher

    monkeypatch.setattr(launcher, "system_plan", lambda *a, **k: (_ for _ in ()).throw(_Planned()))
    scenario = tmp_path / "my3v2.yaml"
    scenario.write_text("world:\n  episode_steps: 40\n")
    for argv, warned in [(["up", "--scenario", str(scenario)], True), (["up"], False)]:
        with pytest.raises(_Planned):
            main(argv + ["--episodes", "1"])
        said = capsys.readouterr().err
        assert ("jam up: warning: no shipped default policy for scenario 'my3v2'" in said  # as agents and jam eval say it
                and "using an untrained seeded actor" in said) == warned, said
