"""A sweep across two hosts: a Ray head and a Ray worker, each in a network namespace of its own made
here and joined by a veth pair with addresses assigned here. The driver runs in the head's namespace;
one cell is pinned to the worker node with a custom resource. No traffic leaves the namespaces."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.alone, pytest.mark.ray]

ROOT = Path(__file__).resolve().parents[1]
HEAD_IP, WORKER_IP, PORT = "10.213.7.1", "10.213.7.2", 6391


def _sh(*cmd, check=True, **kw):
    return subprocess.run(list(cmd), check=check, capture_output=True, text=True, **kw)


def _have_netns() -> bool:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        return False
    name = f"jamprobe{os.getpid()}"
    ok = _sh("ip", "netns", "add", name, check=False).returncode == 0
    _sh("ip", "netns", "del", name, check=False)
    return ok


@pytest.fixture
def two_hosts(tmp_path):
    if not _have_netns():
        pytest.skip("needs root and iproute2 network namespaces")
    tag = os.getpid() % 100000
    head, worker = f"jamh{tag}", f"jamw{tag}"
    vh, vw = f"vjh{tag}", f"vjw{tag}"
    try:
        for ns in (head, worker):
            _sh("ip", "netns", "add", ns)
            _sh("ip", "-n", ns, "link", "set", "lo", "up")
        _sh("ip", "link", "add", vh, "type", "veth", "peer", "name", vw)
        _sh("ip", "link", "set", vh, "netns", head)
        _sh("ip", "link", "set", vw, "netns", worker)
        _sh("ip", "-n", head, "addr", "add", f"{HEAD_IP}/24", "dev", vh)
        _sh("ip", "-n", worker, "addr", "add", f"{WORKER_IP}/24", "dev", vw)
        _sh("ip", "-n", head, "link", "set", vh, "up")
        _sh("ip", "-n", worker, "link", "set", vw, "up")
        yield head, worker
    finally:
        for ns in (head, worker):
            _sh("ip", "netns", "del", ns, check=False)  # takes the veth pair with it


def _env(tmp_path: Path) -> dict:
    paths = [str(ROOT / p) for p in ("jam_interfaces", "jam_sim", "jam_agent", "jam_training")]
    env = {k: v for k, v in os.environ.items() if k != "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"}  # multi-node here
    return {**env, "PYTHONPATH": os.pathsep.join(paths + [os.environ.get("PYTHONPATH", "")]),
            "RAY_USAGE_STATS_ENABLED": "0", "RAY_worker_niceness": "0", "RAY_AUTH_MODE": "token",
            "HOME": str(tmp_path / "home")}  # the cluster's auth token lives in $HOME/.ray/auth_token


def test_a_sweep_spans_two_hosts_and_every_result_arrives(two_hosts, tmp_path):
    import tempfile

    head, worker = two_hosts
    env = _env(tmp_path)
    ray_tmp = Path(tempfile.mkdtemp(prefix="jr", dir="/tmp"))  # short: Ray's Unix sockets live under it
    ray = str(Path(sys.executable).with_name("ray"))
    _sh(ray, "get-auth-token", "--generate", env=env)
    run = lambda ns, *cmd, **kw: _sh("ip", "netns", "exec", ns, *cmd, env=env, **kw)  # noqa: E731
    results = tmp_path / "results"  # one filesystem here: the shared path a cluster needs
    try:
        run(head, ray, "start", "--head", "--node-ip-address", HEAD_IP, "--port", str(PORT), "--num-cpus", "1",
            "--resources", json.dumps({"head_node": 1}), "--include-dashboard", "false", "--disable-usage-stats",
            "--temp-dir", str(ray_tmp), timeout=120)
        run(worker, ray, "start", "--address", f"{HEAD_IP}:{PORT}", "--node-ip-address", WORKER_IP, "--num-cpus",
            "1", "--resources", json.dumps({"worker_node": 1}), "--disable-usage-stats", timeout=120)
        sweep = run(head, sys.executable, "-m", "jam_training.cli", "sweep", "--address", f"{HEAD_IP}:{PORT}",
                    "--strategies", "mappo", "--seeds", "0,1", "--episodes", "4", "--eval-episodes", "2",
                    "--set", "world.episode_steps=40", "--set", "training.episodes_per_update=2",
                    "--place", "*/seed1=worker_node", "--place", "*/seed0=head_node",
                    "--results", str(results), "--json", check=False, timeout=600)
        assert sweep.returncode == 0, sweep.stderr[-3000:]
        out = json.loads(sweep.stdout)
        assert out["trained"] == 2 and out["failures"] == []
        for seed in (0, 1):
            run_dir = results / "paper_2v2" / "mappo" / f"seed{seed}"
            assert json.loads((run_dir / "done.json").read_text())["episodes"] == 4
            assert (run_dir / "policy.safetensors").stat().st_size > 1000
        assert (results / "paper_2v2" / "mappo" / "eval_mappo.json").exists()
        where = {r["job"]: r["node_ip"] for r in out["runs"]}  # each pinned cell ran on its host
        assert where == {"paper_2v2/mappo/seed0": HEAD_IP, "paper_2v2/mappo/seed1": WORKER_IP}
    except subprocess.CalledProcessError as err:
        pytest.fail(f"{err.cmd[3:6]} failed: {err.stderr[-3000:]}")
    finally:
        # every process of the two hosts, and nothing else on this machine (`ray stop` would stop any Ray)
        for ns in (worker, head):
            for pid in _sh("ip", "netns", "pids", ns, check=False).stdout.split():
                _sh("kill", "-9", pid, check=False)
        shutil.rmtree(ray_tmp, ignore_errors=True)
