"""The arguments of every `jam` subcommand (jam_training.cli holds what each one does)."""
from __future__ import annotations

import argparse

from jam_sim.config import project_path, recipe_names

from .console import fill_common_help
from .strategies import ALL_STRATEGIES, TRAINING_STRATEGIES


def _add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="paper_2v2", help="preset name or YAML file (default: paper_2v2)")
    p.add_argument("--recipe", default=None, help=f"training recipe: {' | '.join(recipe_names())} (default: the "
                                                  "scenario's training.recipe, else paper)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override one configuration field, e.g. --set sensing.bearing_noise_std=0.2")


def _project_dir_arg(p: argparse.ArgumentParser, flag: str, relative: str, help_text: str) -> None:
    """A directory whose default is in the project's checkout whatever the current directory; a path
    given on the command line is taken as given (a relative one from the current directory)."""
    p.add_argument(flag, default=str(project_path(relative)), help=f"{help_text} (default: %(default)s)")


def _add_ray_args(p: argparse.ArgumentParser, in_process_default: bool = False) -> None:
    """in_process_default: without --workers and --address the command runs in this process, no Ray."""
    p.add_argument("--workers", type=int, default=None,
                   help="jobs running at once on Ray (default: " + (
                       "none: in this process, without Ray" if in_process_default else
                       "every CPU of the Ray cluster") + "; 1 = one at a time)")
    p.add_argument("--address", default=None,
                   help="join a Ray cluster: 'auto' (ray start on this host) or ray://HOST:PORT (default: "
                        + ("with --workers, " if in_process_default else "") + "a local Ray sized to this machine)")


def _add_loop_args(p: argparse.ArgumentParser, iterations: int, episodes: int) -> None:
    """jam loop's arguments, which jam demo (a short loop) shares."""
    _add_scenario_args(p)
    p.add_argument("--iterations", type=int, default=iterations)
    p.add_argument("--episodes", type=int, default=episodes, help="lockstep episodes per iteration (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="bags, policies and logs, a new or empty directory (default: a temp dir)")
    p.add_argument("--json", action="store_true")


def count_or_seeds(text: str):
    """`jam eval --seeds`: a count (N: seeds 0..N-1), or which seeds (a comma-separated list)."""
    try:
        return [int(v) for v in text.split(",") if v.strip()] if "," in text else int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a count or comma-separated seeds, e.g. 4 or 1,3; got {text!r}") from None


def build_parser(commands) -> argparse.ArgumentParser:
    """The parser of every `jam` subcommand; ``commands`` holds their handlers (cmd_<name>)."""
    parser = argparse.ArgumentParser(prog="jam", description="Distributed RF-jammer simulation, agents and training.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("presets", help="list the scenario presets")
    p.set_defaults(func=commands.cmd_presets)

    p = sub.add_parser("config", help="print a scenario's full configuration as YAML")
    _add_scenario_args(p)
    p.set_defaults(func=commands.cmd_config)

    p = sub.add_parser("sim", help="run episodes on the fast in-process core and print jamming metrics")
    _add_scenario_args(p)
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--envs", type=int, default=64, help="environments stepped together")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", metavar="FILE", help="act with this policy file (default: an untrained actor; jam "
                                                    "eval evaluates the shipped default as agents act with it)")
    p.add_argument("--action-mode", choices=["auto", "stochastic", "deterministic"], default="auto",
                   help="how the jammers act: auto = as an agent would, in the mode the policy file recommends "
                        "(the untrained actor: stochastic)")
    p.add_argument("--deterministic", dest="action_mode", action="store_const", const="deterministic",
                   help="the same as --action-mode deterministic")
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=commands.cmd_sim)

    p = sub.add_parser("demo", help="the main job: a short live loop (2 x 3 episodes: record, train, hot-swap)")
    _add_loop_args(p, iterations=2, episodes=3)
    p.set_defaults(func=commands.cmd_demo)

    p = sub.add_parser("up", help="run the live ROS 2 system: simulator, one agent process per jammer, recorder")
    _add_scenario_args(p)
    p.add_argument("--episodes", type=int, default=None, help="episodes to run (default: until stopped)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--record", metavar="DIR", help="record every topic into this rosbag2 directory")
    p.add_argument("--policy", metavar="FILE", help="policy checkpoint (default: the shipped default policy)")
    p.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep")
    p.add_argument("--rate", type=float, default=10.0, help="steps per second of sim time (realtime: wall rate)")
    p.add_argument("--action-mode", choices=["auto", "stochastic", "deterministic"], default="auto",
                   help="how the agents act: auto = as the policy file recommends (a shipped default: the mode it "
                        "jams more in; a trained run: stochastic); record stochastic episodes to train on them")
    p.add_argument("--deterministic", dest="action_mode", action="store_const", const="deterministic",
                   help="the same as --action-mode deterministic")
    p.add_argument("--log-dir", help="where node logs and summaries go (default: a new jam_up_<time>_* directory "
                                     "beside ROS 2's logs: ROS_LOG_DIR, else ROS_HOME/log, else ~/.ros/log)")
    p.add_argument("--flush-interval", type=float, default=1.0, metavar="S",
                   help="the recorder ends its bag chunk at least every S seconds: a killed recorder loses at "
                        "most that much (default 1.0; 0 = at chunk size only)")
    p.add_argument("--max-restarts", type=int, default=3, metavar="N",
                   help="restarts per agent or recorder that dies, after 0.5, 1, 2 s (default 3)")
    p.add_argument("--first-episode", type=int, default=0, metavar="K",
                   help="number the episodes from K (seed + K, ...); not needed for running agents any more: "
                        "a new simulator run has a new run id")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=commands.cmd_up)

    p = sub.add_parser("train", help="train a policy on the fast in-process collector (resumable)")
    _add_scenario_args(p)
    p.add_argument("--strategy", choices=TRAINING_STRATEGIES, default="mappo")
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--episodes", type=int, default=None,
                   help="episodes to train to (default: training.episodes, 5000); a finished run asked for more "
                        "trains on, unless its schedules count to its total (the best recipe's LR annealing)")
    p.add_argument("--out", required=True, help="run directory; an unfinished or interrupted run there is resumed "
                                                "from its last checkpoint (Ctrl-C and SIGTERM write one)")
    p.add_argument("--tensorboard", action="store_true", help="also write TensorBoard logs")
    p.add_argument("--threads", type=int, default=1, help="CPU threads for the collector's particle filters (the "
                   "same results with any number; keep 1 when runs share the machine: measure first)")
    g = p.add_argument_group("on recorded bags, instead of the in-process collector")
    g.add_argument("--bags", nargs="+", metavar="BAG", help="rosbag2 directories (jam up --record): their complete episodes")
    g.add_argument("--policy", help="the policy to train on (default: the shipped default; '' an untrained actor)")
    g.add_argument("--updates", type=int, help="PPO updates on the recorded batch (default 1)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=commands.cmd_train)

    p = sub.add_parser("eval", help="evaluate a strategy: jammed %% and reward with 95 %% intervals over seeds")
    _add_scenario_args(p)
    p.add_argument("--strategy", choices=ALL_STRATEGIES,
                   help="default: the policy (--policy, else the scenario's shipped default) as its file records: "
                        "its strategy and acting mode, exactly as a live agent acts with it")
    p.add_argument("--policy", help="checkpoint file, run dir or root of seed*/ runs (default: the sweep's, "
                                    "results/runs/<scenario>[_pm<noise>]/<strategy>[_<recipe>]); a --recipe "
                                    "other than the one that trained it is refused")
    p.add_argument("--live", action="store_true",
                   help="run the episodes through the ROS nodes in lockstep (evaluation seed set 0)")
    _add_ray_args(p, in_process_default=True)
    p.add_argument("--noise", type=float, help="bearing noise p_m (rad); shorthand for --set sensing.bearing_noise_std")
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes per seed (default: %(default)s)")
    p.add_argument("--seeds", type=count_or_seeds, default=None,
                   help="seeds (training runs and evaluation sets) to evaluate: a count N (seeds 0..N-1; default 4; "
                        "--live: evaluation set 0 only) or a comma-separated list, e.g. 1,3, as jam sweep takes")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=commands.cmd_eval)

    p = sub.add_parser("ship", help="make a policy the scenario's shipped default (in the repository's source tree), "
                                     "in the mode (stochastic or deterministic) that jams more")
    _add_scenario_args(p)
    p.add_argument("--policy", required=True, metavar="FILE", help="a MAPPO policy file (or run dir) of the scenario")
    p.add_argument("--out", default=None, help="default: jam_agent/jam_agent/policies/default_<scenario>.safetensors "
                                               "of the source tree (scripts/setup.sh installs it for the nodes)")
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes per mode, and of the old default (default: %(default)s)")
    p.add_argument("--force", action="store_true", help="replace the default even with a policy that jams less")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=commands.cmd_ship)

    p = sub.add_parser("loop", help="the live loop: record K episodes, train on the bag, hot-swap, repeat")
    _add_loop_args(p, iterations=3, episodes=10)
    p.add_argument("--policy", help="start from this checkpoint (default: the shipped default policy)")
    p.set_defaults(func=commands.cmd_loop)

    p = sub.add_parser("sweep", help="train + evaluate a grid of runs (resumable), saved under results/runs")
    p.add_argument("--scenarios", default="paper_2v2", help="comma-separated presets")
    p.add_argument("--noise", default="default", help="comma-separated p_m values ('default' = the scenario's)")
    p.add_argument("--strategies", default="mappo,mappo_det,ippo,nopf,heuristic,fixed,random,oracle",
                   help=f"comma-separated, of {', '.join(ALL_STRATEGIES)}")
    p.add_argument("--seeds", default="0,1,2,3")
    p.add_argument("--episodes", type=int, default=5000, help="training episodes per run (default: %(default)s)")
    p.add_argument("--eval-episodes", type=int, default=100)
    _add_ray_args(p)
    p.add_argument("--place", action="append", metavar="PATTERN=RESOURCE",
                   help="run the jobs whose name matches PATTERN (e.g. '*/seed1') on nodes offering the Ray "
                        "custom resource RESOURCE (ray start --resources)")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a field in every cell")
    p.add_argument("--recipe", default=None, help=f"training recipe: {' | '.join(recipe_names())} (default paper)")
    _project_dir_arg(p, "--results", "results/runs", "where runs are saved")
    p.add_argument("--dry-run", action="store_true", help="list the runs and evaluations left to do, and stop")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=commands.cmd_sweep)

    p = sub.add_parser("ablate", help="the ablation grid: paper + each change, best - each change (resumable)")
    p.add_argument("--scenario", default="paper_2v2")
    p.add_argument("--seeds", default="0,1,2,3")
    p.add_argument("--episodes", type=int, default=5000, help="training episodes per run (default: %(default)s)")
    p.add_argument("--eval-episodes", type=int, default=100)
    _add_ray_args(p)
    p.add_argument("--rows", help="comma-separated row slugs (default: every row)")
    _project_dir_arg(p, "--results", "results/ablation", "where the ablation's runs are saved")
    p.add_argument("--dry-run", action="store_true", help="list the runs and evaluations left to do, and stop")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=commands.cmd_ablate)

    p = sub.add_parser("marl", help="train a BenchMARL algorithm (mappo, ippo, masac, ...) on a scenario, then "
                                    "evaluate it on jam eval's episodes (resumable by seed)")
    p.add_argument("--algorithm", default="mappo", help="mappo | ippo | masac | isac | maddpg | iddpg")
    p.add_argument("--scenario", default="paper_2v2")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="override a scenario field")
    p.add_argument("--experiment", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a BenchMARL ExperimentConfig field (default: the library's defaults)")
    p.add_argument("--seeds", default="0,1,2,3")
    p.add_argument("--episodes", type=int, default=5000, help="training episodes per seed (default: %(default)s)")
    p.add_argument("--eval-episodes", type=int, default=100)
    _project_dir_arg(p, "--results", "results/runs", "where runs are saved")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=commands.cmd_marl)

    p = sub.add_parser("report", help="write docs/results.md and its figures from saved runs, or docs/reliability.md "
                                      "from running every fault and bad input")
    p.add_argument("what", nargs="?", choices=["results", "reliability"], default="results",
                   help="results: the results page (default); reliability: the fault and bad-input page")
    p.add_argument("--quick", action="store_true", help="reliability: only the checks that take seconds")
    p.add_argument("--json", action="store_true")
    _project_dir_arg(p, "--results", "results/runs", "the sweep's runs")
    p.add_argument("--ablation", nargs="*", default=None,
                   help="ablation results directories: one table each (default: the checkout's, with the "
                        "checkout's --results only; the flag alone: none)")
    p.add_argument("--long-runs", default=None,
                   help="runs trained to 15,000 episodes (jam sweep --results): Fig. 4 takes its 30° curves from "
                        "there; a table sets each beside its 5,000-episode evaluation (default: the checkout's "
                        "results/runs_15k, with the checkout's --results only; \"\": none)")
    _project_dir_arg(p, "--docs", "docs", "where the page and its figures are written")
    p.set_defaults(func=commands.cmd_report)

    p = sub.add_parser("swap", help="hot-swap a policy checkpoint into running agents")
    p.add_argument("--policy", required=True, metavar="FILE")
    p.add_argument("--agent", action="append", metavar="NAME", help="e.g. jammer_0 (default: every agent)")
    p.add_argument("--agents", type=int, default=0, metavar="N",
                   help="agents to wait for (default: the scenario's jammer count)")
    p.add_argument("--scenario", default="paper_2v2", help="preset name or YAML file (for the jammer count)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=commands.cmd_swap)

    from jam_bag.cli import add_bag_commands

    add_bag_commands(sub)

    p = sub.add_parser("bench", help="measure speed and memory: core | env | ros | train | sweep")
    p.add_argument("target", choices=["core", "env", "ros", "train", "sweep"],
                   help="env: the TorchRL env against the core (needs requirements-marl.txt)")
    p.add_argument("--envs", type=int, default=None, help="bench env only: environments stepped together (default 64)")
    _add_scenario_args(p)
    p.add_argument("--quick", action="store_true", help="fewer repetitions (smoke test)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=commands.cmd_bench)
    fill_common_help(parser)
    return parser
