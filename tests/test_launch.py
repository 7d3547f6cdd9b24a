"""The XML launch file (for full ROS installs) and `jam up` start the same system."""
import ast
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

from jam_sim.config import load_scenario
from jam_training.live.launcher import system_plan

LAUNCH = Path(__file__).resolve().parents[1] / "jam_training" / "launch" / "jam_system.launch.xml"
# jam up's own bookkeeping / defaults; autostart: jam up drives the agents' lifecycle itself, a
# plain `ros2 launch` (no lifecycle manager) lets them configure and activate themselves
RUN_LOCAL = {"stats_path", "summary_path", "overrides", "autostart"}


def launch_nodes(args: dict) -> list[tuple]:
    """Evaluate the launch file's nodes for the given arguments (the subset of launch XML it uses)."""
    root = ET.parse(LAUNCH).getroot()
    values = {a.get("name"): a.get("default") for a in root.findall("arg")}
    values.update({k: str(v) for k, v in args.items()})

    def subst(text: str) -> str:
        text = re.sub(r"\$\(var (\w+)\)", lambda m: values[m.group(1)], text)
        inner = re.fullmatch(r"\$\(eval '(.*)'\)", text)
        # $(eval ...) is the launch file's own python expression; launch turns its result into text
        return str(eval(inner.group(1).replace("\\'", "'"))) if inner else text

    nodes = []
    for n in root.findall("node"):
        cond = n.get("unless")
        if cond is not None and yaml.safe_load(subst(cond)) is True:
            continue
        params = {}
        for p in n.findall("param"):
            raw = subst(p.get("value"))
            val = yaml.safe_load(raw) if raw != "" else ""
            if isinstance(val, str) and raw.startswith("["):
                val = ast.literal_eval(raw)
            params[p.get("name")] = val
        ns = "/" + n.get("namespace", "").strip("/") if n.get("namespace") else "/"
        nodes.append((n.get("pkg"), n.get("exec"), n.get("name"), ns, params))
    return nodes


def plan_nodes(**kw) -> list[tuple]:
    cfg = load_scenario(kw.get("scenario", "paper_2v2"))
    plan = system_plan(cfg, kw.get("scenario", "paper_2v2"), [], kw.get("seed", 0), kw.get("episodes", 0),
                       kw.get("policy", ""), kw.get("record", ""), kw.get("mode", "lockstep"), kw.get("rate", 10.0),
                       kw.get("action_mode", "auto"), kw.get("command_timeout", 1.0), run_dir="/tmp/x")
    return [(s.package, s.executable, s.name, s.namespace,
             {k: v for k, v in s.parameters.items() if k not in RUN_LOCAL}) for s in plan]


def _norm(nodes):
    return sorted((p, e, n, ns, sorted(params.items(), key=lambda kv: kv[0])) for p, e, n, ns, params in nodes)


@pytest.mark.parametrize("args", [
    {},
    {"scenario": "paper_2v2_beam45", "seed": 7, "episodes": 3, "record": "/tmp/bag", "policy": "/tmp/p.safetensors",
     "action_mode": "stochastic", "mode": "realtime", "rate": 20.0},
])
def test_launch_file_and_jam_up_agree(args):
    xml = launch_nodes({k: (str(v).lower() if isinstance(v, bool) else v) for k, v in args.items()})
    assert _norm(xml) == _norm(plan_nodes(**args))


def test_launch_deterministic_is_the_shorthand_jam_up_has():
    """deterministic:=true (the argument before action_mode existed) still makes the agents act with
    the policy mean, as jam up --deterministic does; it is not silently ignored."""
    for value in ("true", "True"):
        assert _norm(launch_nodes({"deterministic": value})) == _norm(plan_nodes(action_mode="deterministic"))
    assert _norm(launch_nodes({"deterministic": "false", "action_mode": "stochastic"})) == \
        _norm(plan_nodes(action_mode="stochastic"))


@pytest.mark.ros
def test_launch_file_is_installed_with_the_package():
    from ament_index_python.packages import get_package_share_directory

    installed = Path(get_package_share_directory("jam_training")) / "launch" / LAUNCH.name
    assert installed.read_text() == LAUNCH.read_text()
