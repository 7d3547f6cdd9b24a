"""`jam train` as a user meets it: its summary, a finished run asked again, Ctrl-C / SIGTERM and the
checkpoint they write (resumed bit-identically), and default paths that do not depend on the
current directory."""
import csv
import json
import os
import signal
from pathlib import Path

import pytest

from jam_sim.config import load_scenario
from jam_training.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
TINY = {"world.episode_steps": 40, "filter.num_particles": 64, "training.episodes_per_update": 2}
TINY_SET = [a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]


def _train(out, episodes: int, *extra: str) -> int:
    return main(["train", "--out", str(out), "--episodes", str(episodes), "--no-progress", *TINY_SET, *extra])


def _curve(out) -> list[dict]:
    with (Path(out) / "curve.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def test_the_summary_is_short_and_tells_what_was_trained_how_it_ended_and_what_next(tmp_path, capsys, monkeypatch):
    """--episodes 6: the table says 6 episodes (not the config's 5000), the final all-jammed % and
    reward of the curve's last updates, where the policy and curve are, and how to evaluate it; it
    lists no configuration rows. --json holds everything, the configuration included."""
    monkeypatch.setenv("COLUMNS", "200")
    assert _train(tmp_path / "run", 6) == 0
    out, err = capsys.readouterr()
    rows = _curve(tmp_path / "run")
    assert len(rows) == 3 and rows[-1]["episodes"] == "6"
    mean = {k: sum(float(r[k]) for r in rows) / 3 for k in ("all_jammed_pct", "mean_episode_reward")}
    table = {cells[1].strip(): cells[2].strip() for cells in (line.split("│") for line in out.splitlines())
             if len(cells) == 4}
    assert "config" not in out and len(table) < 12
    assert table["episodes trained"] == "6"
    assert table["all jammed % (last 3 updates, 6 episodes)"] == f"{mean['all_jammed_pct']:.3f}"
    assert table["episode reward (last 3 updates, 6 episodes)"] == f"{mean['mean_episode_reward']:,.3f}"
    assert table["policy"] == str(tmp_path / "run" / "policy.safetensors")
    assert table["curve"] == str(tmp_path / "run" / "curve.csv")
    assert f"jam eval --policy {tmp_path / 'run' / 'policy.safetensors'} --set world.episode_steps=40" in err
    assert _train(tmp_path / "run", 6, "--json") == 0
    result = json.loads(capsys.readouterr().out)
    assert result["episodes"] == 6 and result["final"]["all_jammed_pct"] == pytest.approx(mean["all_jammed_pct"],
                                                                                          abs=1e-3)
    assert result["config"]["training"]["episodes"] == 6  # the record says what the run trained to
    assert result["curve"] == str(tmp_path / "run" / "curve.csv") and result["already_finished"] is True


def test_a_finished_run_asked_again_says_nothing_was_trained_and_how_to_train_on(tmp_path, capsys):
    from jam_training.learning.train import finished_lines

    assert _train(tmp_path / "run", 4, "--json") == 0
    assert json.loads(capsys.readouterr().out)["already_finished"] is False
    assert _train(tmp_path / "run", 4) == 0
    err = capsys.readouterr().err
    assert "already finished at 4 episodes: nothing trained" in err and "--episodes 8" in err
    assert _train(tmp_path / "run", 8, "--json") == 0  # the paper recipe trains on, as the message says
    assert json.loads(capsys.readouterr().out)["episodes"] == 8
    best = load_scenario("paper_2v2", TINY, recipe="best")  # LR annealing counts to the total: not trained on
    lines = finished_lines({"episodes": 4, "policy": str(tmp_path / "run" / "policy.safetensors")}, best)
    assert "not trained further" in lines[1] and "another --out" in lines[1]


def test_an_interrupt_while_collecting_checkpoints_the_last_update_and_resumes_bit_identically(tmp_path, interrupt_collection):
    """A checkpoint every 50 updates, interrupted during the third update's collection: the run
    writes the resume state of its second update (not only what the last periodic checkpoint had),
    and resumed from there ends bit-identical to a run never interrupted."""
    from jam_training.learning.train import TrainingInterrupted, train_run

    cfg = load_scenario("paper_2v2", TINY)
    assert cfg.training.checkpoint_every == 50
    full = train_run(cfg, "mappo", 3, tmp_path / "full", episodes=8, progress=False)
    restore_collection = interrupt_collection(3)
    with pytest.raises(TrainingInterrupted) as stop:
        train_run(cfg, "mappo", 3, tmp_path / "part", episodes=8, progress=False)
    assert (stop.value.episodes, stop.value.checkpoint_episodes, stop.value.signum) == (4, 4, signal.SIGINT)
    assert "the same command resumes from it" in stop.value.lines()[-1]
    restore_collection()
    resumed = train_run(cfg, "mappo", 3, tmp_path / "part", episodes=8, progress=False)
    assert resumed["policy_version"] == full["policy_version"]
    assert [r["update"] for r in _curve(tmp_path / "part")] == ["1", "2", "3", "4"]


@pytest.mark.parametrize("signum, during, code", [(signal.SIGTERM, "update", 143), (signal.SIGINT, "collect", 130)])
def test_jam_train_stopped_by_a_signal_says_so_checkpoints_and_the_same_command_resumes(
        tmp_path, monkeypatch, capsys, signum, during, code):
    """SIGTERM during an update: the update ends first, then its resume state is written (exit 143).
    Ctrl-C while collecting: the batch is dropped at once (exit 130). Either way the message names
    the episodes done and the checkpoint, and the same command finishes the run bit-identically."""
    import jam_training.learning.train as train_mod
    from jam_training.learning.mappo import Learner

    assert _train(tmp_path / "full", 8, "--seed", "4", "--json") == 0
    full = json.loads(capsys.readouterr().out)
    handlers = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    calls = []
    if during == "update":
        real = Learner.update

        def update(self, *args, **kwargs):
            calls.append(1)
            if len(calls) == 2:
                os.kill(os.getpid(), signum)  # handled at once: it has to wait for the update to end
            return real(self, *args, **kwargs)
        monkeypatch.setattr(Learner, "update", update)
    else:
        real = train_mod.collect

        def collect(*args, **kwargs):
            calls.append(1)
            if len(calls) == 3:
                os.kill(os.getpid(), signum)
            return real(*args, **kwargs)
        monkeypatch.setattr(train_mod, "collect", collect)
    assert _train(tmp_path / "part", 8, "--seed", "4") == code
    err = capsys.readouterr().err
    assert "interrupted" in err and "after 4 of 8 episodes" in err
    assert "holds 4 episodes: the same command resumes from it" in err and "written just now" in err
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == handlers  # gone with the run
    monkeypatch.undo()
    assert len(_curve(tmp_path / "part")) == 2
    assert _train(tmp_path / "part", 8, "--seed", "4", "--json") == 0
    assert json.loads(capsys.readouterr().out)["policy_version"] == full["policy_version"]


def test_default_result_paths_are_in_the_checkout_from_any_directory(tmp_path, monkeypatch, capsys):
    """From /tmp, `jam sweep` once looked for /tmp/results/runs: the defaults are the checkout's
    (JAM_ROOT from env.sh, else found from the package), an explicit relative path stays relative."""
    from jam_sim.config import project_root

    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("JAM_ROOT", raising=False)
    assert project_root() == ROOT  # found from the package's location
    parser = build_parser()
    assert parser.parse_args(["sweep"]).results == str(ROOT / "results/runs")
    assert parser.parse_args(["ablate"]).results == str(ROOT / "results/ablation")
    report = parser.parse_args(["report"])
    assert (report.results, report.docs) == (str(ROOT / "results/runs"), str(ROOT / "docs"))
    assert report.long_runs is None  # the checkout's results/runs_15k, with the checkout's results only
    assert parser.parse_args(["sweep", "--results", "mine"]).results == "mine"
    # jam eval's trained runs and jam report's ablation tables and page text, from here too
    from jam_training.evaluation.policies import default_runs
    from jam_training.experiments.report import shown

    assert default_runs("mappo_det", "paper_2v2", "best") == ROOT / "results/runs/paper_2v2/mappo_best"
    assert shown(ROOT / "results/runs_15k") == Path("results/runs_15k") and shown(tmp_path) == tmp_path
    monkeypatch.setenv("JAM_ROOT", str(tmp_path / "elsewhere"))
    assert build_parser().parse_args(["marl"]).results == str(tmp_path / "elsewhere" / "results/runs")
    monkeypatch.setenv("COLUMNS", "400")  # argparse wraps a long path anywhere
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    assert f"(default: {tmp_path / 'elsewhere' / 'results/runs'})" in capsys.readouterr().out


def test_a_trained_policy_records_its_whole_training_scenario_for_the_mismatch_warnings(tmp_path):
    """--set included: evaluated with the same --set it warns of nothing; on the bare preset, of the
    particle count it was trained with (rebuilt from the preset name alone, both were wrong)."""
    from jam_agent.checkpoint import read_metadata, training_mismatches

    assert _train(tmp_path / "run", 2) == 0
    policy = tmp_path / "run" / "policy.safetensors"
    meta = read_metadata(policy)
    assert training_mismatches(meta, load_scenario("paper_2v2", TINY), policy) == []
    assert [m.field for m in training_mismatches(meta, load_scenario("paper_2v2"), policy)] == ["filter.num_particles"]


def test_offline_training_tells_deterministically_acted_episodes_and_refuses_a_jam_train_run(tmp_path):
    """Deterministic acting (the shipped defaults' mode) records the policy mean: PPO cannot move the
    mean on such episodes, and --bags says so; a jam train run directory is not overwritten."""
    import numpy as np
    import torch

    from jam_sim.config import ConfigError
    from jam_training.data.offline import _acted_deterministically, train_on_bags
    from jam_training.learning.rollouts import RolloutBatch
    from jam_training.learning.train import new_learner

    cfg = load_scenario("paper_2v2", TINY, recipe="best")
    learner = new_learner(cfg, "mappo", 0)
    D = learner.actors[0].input_dim
    inputs = np.random.default_rng(0).normal(size=(1, 3, 2, D)).astype(np.float32)
    with torch.no_grad():
        mean = learner.actors[0](torch.from_numpy(inputs))[0].double().numpy()
    batch = RolloutBatch(inputs=inputs, actions=mean, log_probs=np.zeros((1, 3, 2)), rewards=np.zeros((1, 3, 2)),
                         jammed=np.zeros((1, 3, 2), bool), episodes=np.zeros(1, np.int64), versions=["v"])
    assert _acted_deterministically(learner, batch)
    batch.actions = mean + 0.05  # sampled: about the std (0.135) away from the mean
    assert not _acted_deterministically(learner, batch)
    assert _train(tmp_path / "run", 2) == 0
    with pytest.raises(ConfigError, match="is a jam train run: give --bags training its own --out"):
        train_on_bags(cfg, [tmp_path], None, 0, tmp_path / "run")
