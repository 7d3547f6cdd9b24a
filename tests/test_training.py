"""GAE, the PPO update, learner checkpoints and refusal of bad checkpoint files."""
import json
import pickle

import numpy as np
import pytest
import torch

from jam_agent.checkpoint import CheckpointError, load_acting_policy, load_policy, read_metadata, save_policy
from jam_agent.team import JammerTeam, make_actor
from jam_sim.config import load_scenario
from jam_training.learning.mappo import Learner, gae
from jam_training.learning.rollouts import collect
from jam_training.learning.train import RunPaths, load_learner, save_learner, train_run


def test_gae_hand_computed():
    r = np.array([1.0, 0.0, 2.0])
    v = np.array([0.5, 1.0, 0.0])
    g, lam = 0.9, 0.8
    # deltas: d2 = 2 - 0 = 2; d1 = 0 + 0.9*0 - 1 = -1; d0 = 1 + 0.9*1 - 0.5 = 1.4
    a2 = 2.0
    a1 = -1.0 + g * lam * a2  # 0.44
    a0 = 1.4 + g * lam * a1  # 1.7168
    adv, ret = gae(r, v, g, lam)
    assert adv == pytest.approx([a0, a1, a2])
    assert ret == pytest.approx([a0 + 0.5, a1 + 1.0, a2 + 0.0])


def test_gae_lambda_one_gives_discounted_returns():
    r = np.array([[1.0, 2.0, 3.0, 4.0]])
    v = np.array([[9.0, -3.0, 0.5, 7.0]])
    _, ret = gae(r, v, 0.5, 1.0)
    expected = [1 + 0.5 * 2 + 0.25 * 3 + 0.125 * 4, 2 + 0.5 * 3 + 0.25 * 4, 3 + 0.5 * 4, 4]
    assert ret[0] == pytest.approx(expected)


@pytest.fixture(scope="module")
def small():
    cfg = load_scenario("paper_2v2", {"world.episode_steps": 50, "filter.num_particles": 100,
                                       "training.minibatch_size": 50})
    learner = Learner.create("mappo", 5, 2, cfg.policy, cfg.training, seed=0)
    batch = collect(cfg, JammerTeam(cfg, learner.acting(), 4), [1, 2, 3, 4])
    return cfg, learner, batch


def _losses(learner, batch, cfg):
    """The critic's value loss (MSE to the GAE returns) on the whole batch, without updating."""
    from jam_training.learning.mappo import gae as _gae
    values = learner.values(batch)
    adv, ret = _gae(batch.rewards.mean(-1), values, cfg.training.discount, cfg.training.gae_lambda)
    with torch.no_grad():
        v = learner.critics[0](torch.from_numpy(batch.critic_inputs()))
        value_loss = float((v.double() - torch.from_numpy(ret)).pow(2).mean())
    return value_loss


def test_ppo_update_lowers_the_loss_on_a_fixed_batch(small):
    cfg, learner, batch = small
    before_value = _losses(learner, batch, cfg)
    x = torch.from_numpy(batch.inputs.reshape(-1, 5))
    a = torch.from_numpy(batch.actions.reshape(-1)).float()
    values = learner.values(batch)
    adv, _ = gae(batch.rewards.mean(-1), values, cfg.training.discount, cfg.training.gae_lambda)
    adv = np.repeat(adv[..., None], 2, axis=-1).reshape(-1)
    adv_t = torch.from_numpy((adv - adv.mean()) / adv.std()).float()
    with torch.no_grad():
        before_surrogate = float((learner.actors[0].log_prob(x, a)[0] * adv_t).mean())
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):
        stats = learner.update(batch, cfg.training, gen)
    after_value = _losses(learner, batch, cfg)
    with torch.no_grad():
        after_surrogate = float((learner.actors[0].log_prob(x, a)[0] * adv_t).mean())
    assert after_value < 0.7 * before_value  # the critic fits the returns
    assert after_surrogate > before_surrogate  # likelier actions where the advantage is positive
    assert stats["gradient_steps"] == 2 * (4 * 50 * 2) // 50


def test_learner_checkpoint_round_trip_resumes_exactly(small, tmp_path):
    cfg, _, batch = small
    a = Learner.create("mappo", 5, 2, cfg.policy, cfg.training, seed=3)
    a.update(batch, cfg.training, torch.Generator().manual_seed(1))
    path = tmp_path / "ckpt.safetensors"
    save_learner(path, a, cfg, "mappo", "belief", seed=3)
    b = load_learner(path, cfg, "mappo", seed=3)
    assert b.updates == 1 and b.episodes == 4
    for pa, pb in zip(list(a.actors[0].parameters()) + list(a.critics[0].parameters()),
                      list(b.actors[0].parameters()) + list(b.critics[0].parameters())):
        assert torch.equal(pa, pb)
    sa = a.update(batch, cfg.training, torch.Generator().manual_seed(2))
    sb = b.update(batch, cfg.training, torch.Generator().manual_seed(2))
    assert sa == sb  # optimizer state came back too
    for pa, pb in zip(a.actors[0].parameters(), b.actors[0].parameters()):
        assert torch.equal(pa, pb)


def test_ippo_round_trip(small, tmp_path):
    cfg, _, batch = small
    a = Learner.create("ippo", 5, 2, cfg.policy, cfg.training, seed=4)
    a.update(batch, cfg.training, torch.Generator().manual_seed(1))
    save_learner(tmp_path / "i.safetensors", a, cfg, "ippo", "belief", seed=4)
    b = load_learner(tmp_path / "i.safetensors", cfg, "ippo", seed=4)
    for w in range(2):
        for pa, pb in zip(a.actors[w].parameters(), b.actors[w].parameters()):
            assert torch.equal(pa, pb)
    assert not torch.equal(next(a.actors[0].parameters()), next(a.actors[1].parameters()))


def test_policy_round_trip_and_metadata(tmp_path):
    cfg = load_scenario()
    actor = make_actor(cfg, 9)
    v = save_policy(tmp_path / "p.safetensors", actor, cfg, training_episodes=12)
    ck = load_policy(tmp_path / "p.safetensors", cfg)
    assert ck.version == v and ck.metadata["training_episodes"] == "12"
    assert ck.metadata["scenario"] == "paper_2v2" and ck.metadata["encoding"] == "paper"
    for pa, pb in zip(actor.parameters(), ck.actor.parameters()):
        assert torch.equal(pa, pb)


@pytest.mark.parametrize("load_policy", [load_policy, load_acting_policy])  # the trainer's, and the agents' (no torch)
def test_mismatched_checkpoints_are_refused(tmp_path, load_policy):
    cfg3 = load_scenario("paper_2v3")
    save_policy(tmp_path / "m3.safetensors", make_actor(cfg3, 0), cfg3)
    with pytest.raises(CheckpointError, match="3 adversaries"):
        load_policy(tmp_path / "m3.safetensors", load_scenario())
    two = load_scenario("paper_2v2", {"policy.jammer_index": True})
    three = two.with_overrides({"world.jammers": [{"position": [0, 50], "facing": 0.0}] * 3})
    save_policy(tmp_path / "idx.safetensors", make_actor(three, 0), three)
    with pytest.raises(CheckpointError, match="index of 3 jammers"):
        load_policy(tmp_path / "idx.safetensors", two)
    raw = load_scenario()
    save_policy(tmp_path / "raw.safetensors", make_actor(raw, 0, observation="raw"), raw, observation="raw")
    with pytest.raises(CheckpointError, match="observation"):
        load_policy(tmp_path / "raw.safetensors", raw)


def test_a_policy_brings_its_own_input_format(tmp_path):
    """Encoding and jammer index are the policy's: a team acting with it builds exactly its input,
    whatever the scenario's default encoding (an agent needs no recipe to run a best-recipe file)."""
    cos = load_scenario("paper_2v2", {"filter.encoding": "cossin", "policy.jammer_index": True})
    save_policy(tmp_path / "cos.safetensors", make_actor(cos, 0), cos)
    ckpt = load_policy(tmp_path / "cos.safetensors", load_scenario())
    assert (ckpt.actor.encoding, ckpt.actor.index_size, ckpt.actor.input_dim) == ("cossin", 2, 1 + 3 * 2 + 2)
    team = JammerTeam(load_scenario(), ckpt.actor, 3)
    bearings = np.zeros((3, 2, 2))
    x = team.inputs(bearings, np.zeros((3, 2)))
    assert x.shape == (3, 2, 9)
    np.testing.assert_array_equal(x[:, :, -2:], np.broadcast_to(np.eye(2, dtype=np.float32), (3, 2, 2)))
    only_1 = JammerTeam(load_scenario(), ckpt.actor, 1, jammer_ids=[1])  # a live agent: its own index only
    assert only_1.inputs(bearings[:1, 1:], np.zeros((1, 1)))[0, 0, -2:].tolist() == [0.0, 1.0]


class _Evil:
    def __reduce__(self):
        import os
        return (os.system, (f"touch {self.marker}",))


@pytest.mark.parametrize("load_policy", [load_policy, load_acting_policy])
def test_code_carrying_and_corrupt_files_are_refused_without_running_code(tmp_path, load_policy):
    marker = tmp_path / "pwned"
    evil = _Evil()
    evil.marker = marker
    bad = tmp_path / "evil.safetensors"
    bad.write_bytes(pickle.dumps(evil))
    torch_pickle = tmp_path / "evil.pt"
    torch.save({"x": evil}, torch_pickle)
    for f in (bad, torch_pickle):
        with pytest.raises(CheckpointError, match="not a safetensors"):
            load_policy(f)
    assert not marker.exists()
    good = tmp_path / "good.safetensors"
    save_policy(good, make_actor(load_scenario(), 0), load_scenario())
    (tmp_path / "cut.safetensors").write_bytes(good.read_bytes()[:-100])
    with pytest.raises(CheckpointError):
        load_policy(tmp_path / "cut.safetensors")
    # flipped weight bytes: the version hash no longer matches
    data = bytearray(good.read_bytes())
    data[-8:] = b"\x00\x00\x80\x3f" * 2
    (tmp_path / "flip.safetensors").write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="version"):
        load_policy(tmp_path / "flip.safetensors")
    with pytest.raises(CheckpointError, match="no such"):
        read_metadata(tmp_path / "missing.safetensors")


def test_train_run_resumes_where_it_stopped(tmp_path):
    cfg = load_scenario("paper_2v2", {"world.episode_steps": 40, "filter.num_particles": 64,
                                       "training.episodes_per_update": 2, "training.checkpoint_every": 1})
    full = train_run(cfg, "mappo", 5, tmp_path / "full", episodes=6, progress=False)
    part = train_run(cfg, "mappo", 5, tmp_path / "part", episodes=4, progress=False)
    assert part["episodes"] == 4
    with (tmp_path / "part" / "curve.csv").open("a") as f:  # a row written after the last checkpoint
        f.write("3,6,0,0,0,0,0,0,0,0,0,99\n")
    resumed = train_run(cfg, "mappo", 5, tmp_path / "part", episodes=6, progress=False)
    assert resumed["episodes"] == 6
    assert resumed["policy_version"] == full["policy_version"]  # bit-identical to an uninterrupted run
    rows = (tmp_path / "part" / "curve.csv").read_text().strip().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["1", "2", "3"]  # the redone update replaced it
    seconds = [float(r.split(",")[-1]) for r in rows[1:]]
    assert seconds[0] < seconds[1] < seconds[2] < 99  # the run's training time, counted on across the resume
    done = json.loads((tmp_path / "part" / "done.json").read_text())
    assert done["episodes"] == 6
    # what the last digits depend on is on record (the committed runs once failed bit for bit on AVX2)
    assert done["platform"]["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert done["platform"]["torch"] == torch.__version__ and done["platform"]["machine"]
    import llvmlite.binding  # what numba compiled the filters for: a VM's model name does not say
    assert done["platform"]["numba_target_cpu"] == llvmlite.binding.get_host_cpu_name()


def test_a_run_directory_is_trained_by_one_process_at_a_time(tmp_path):
    """A second trainer on a run another process is training is refused before it touches the run
    (two sweeps over the same results once appended the same rows twice to a curve.csv)."""
    import subprocess
    import sys

    from jam_training.learning.train import RunBusy, train_run

    run = tmp_path / "run"
    run.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import fcntl, sys, time; f = open(sys.argv[1], 'a'); "
                               "fcntl.flock(f, fcntl.LOCK_EX); print('locked', flush=True); time.sleep(60)",
                               str(run / ".lock")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        cfg = load_scenario("paper_2v2", {"world.episode_steps": 20, "filter.num_particles": 32,
                                          "training.episodes_per_update": 2})
        with pytest.raises(RunBusy, match="another process is training this run"):
            train_run(cfg, "mappo", 0, run, episodes=2, progress=False)
        assert not (run / "curve.csv").exists()
    finally:
        holder.kill()
        holder.wait()
    assert train_run(cfg, "mappo", 0, run, episodes=2, progress=False)["episodes"] == 2  # the lock went with it


def test_what_a_run_directory_holds_besides_a_run_is_named_hidden_files_aside(tmp_path):
    """jam train --out refuses a directory holding what no run writes (a bag's metadata.yaml), but not
    one where the Finder or an editor left a hidden file."""
    run = tmp_path / "run"
    run.mkdir()
    for name in ("curve.csv", "checkpoint.safetensors.tmp", "policy_jammer_1.safetensors", ".lock", ".DS_Store",
                 ".curve.csv.swp"):
        (run / name).write_text("")
    assert RunPaths(run).foreign() == []
    (run / "metadata.yaml").write_text("")
    assert RunPaths(run).foreign() == ["metadata.yaml"]
    assert RunPaths(tmp_path / "none").foreign() == []


def test_a_sweep_task_takes_sigint_for_its_checkpoint_and_leaves_sigterm_to_ray():
    """In a Ray worker, SIGINT is Ray's cancel (the sweep's Ctrl-C): train_run stops at a checkpoint.
    SIGTERM is how Ray stops a worker it retries (ray stop, a drained node): left as it was."""
    import signal

    from jam_training.learning.train import _Stopper

    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    with _Stopper([signal.SIGINT]) as stop:
        assert signal.getsignal(signal.SIGTERM) is before[0]
        assert signal.getsignal(signal.SIGINT) == stop._handle
    with _Stopper(True) as stop:  # jam train: both
        assert signal.getsignal(signal.SIGTERM) == stop._handle == signal.getsignal(signal.SIGINT)
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before



# a best-recipe batch of the real size (20 episodes: 16,000 samples, activations of 4-8 MB), with
# the collector cheap (64 particles); argv: out_dir, "kept" | "default"
_WITH_THE_ALLOCATOR = """
import csv, json, resource, sys
import numpy as np, torch
from safetensors.torch import load_file
import jam_training.learning.train as train
from jam_agent.team import JammerTeam
from jam_sim.config import load_scenario
if sys.argv[2] == "default":  # glibc as it comes: large blocks by mmap, the heap's top given back
    train.keep_freed_memory = lambda: False
cfg = load_scenario("paper_2v2", {"filter.num_particles": 64}, recipe="best")
if sys.argv[3] == "faults":  # page faults of each update on one batch (the first one warms up)
    if sys.argv[2] == "kept":
        train.keep_freed_memory()
    torch.set_num_threads(1)
    learner = train.new_learner(cfg, "mappo", 0)
    n = cfg.training.episodes_per_update
    batch = train.collect(cfg, JammerTeam(cfg, learner.acting(), n), [train.training_seed(0, k) for k in range(n)])
    faults = []
    for k in range(4):
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        learner.update(batch, cfg.training, torch.Generator().manual_seed(k))
        faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
    print(json.dumps(faults))
else:
    train.train_run(cfg, "mappo", 1, sys.argv[1], episodes=40, progress=False, num_threads=2)
    rows = [{k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader(open(sys.argv[1] + "/curve.csv"))]
    weights = {k: v.tolist() for k, v in load_file(sys.argv[1] + "/checkpoint.safetensors").items()}
    print(json.dumps({"rows": rows, "weights": weights}))
"""


def _with_the_allocator(out_dir, allocator: str, what: str):
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _WITH_THE_ALLOCATOR, str(out_dir), allocator, what],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_keeping_freed_memory_leaves_training_bit_identical(tmp_path):
    """The trainer keeps freed tensor memory mapped (learning/allocator.py); glibc's default serves
    the same blocks another way. Two best-recipe updates: the curves and every tensor of the resume
    state (critic, optimizer, statistics) are the same."""
    kept, default = (_with_the_allocator(tmp_path / a, a, "train") for a in ("kept", "default"))
    assert len(kept["rows"]) == 2
    assert kept == default


def test_keeping_freed_memory_stops_refaulting_the_same_pages(tmp_path):
    """What the setting is for: an update, redone on the same batch, faults its activations' pages
    in again and again under glibc's default; with the memory kept, a few times fewer faults."""
    kept, default = (sum(_with_the_allocator(tmp_path, a, "faults")) for a in ("kept", "default"))
    assert default > 20_000  # four updates: 59,000-102,000 here, against 14,000-22,000 kept
    assert kept < default / 2
