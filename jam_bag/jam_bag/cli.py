"""`jam bag ...`: info / play / recover.  Hook into a command line with
``add_bag_commands(subparsers)`` (each subcommand sets ``func``, which returns an exit code)."""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

from jam_bag import BagError, bag_info, recover
from jam_contract.records import sec_nanosec


def _error(err) -> int:
    print(f"jam bag: error: {err}", file=sys.stderr)
    return 1


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB"):
        if n < 1024:
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024.0
    return f"{n:.1f} GiB"


def _time(ns: Optional[int]) -> str:
    if ns is None:
        return "-"
    sec, nsec = sec_nanosec(ns)
    return f"{time.strftime('%b %d %Y %H:%M:%S', time.localtime(sec))}.{nsec:09d} ({sec}.{nsec:09d})"


def _status(info: dict) -> str:
    if info["finalized"]:
        return "finalized" if info["metadata_present"] else "finalized (a lone .mcap file, with summary and footer)"
    why = [] if info["metadata_present"] else ["no metadata.yaml"]
    if info["unlisted_files"]:
        why.append("files missing from metadata.yaml: " + ", ".join(info["unlisted_files"]))
    unfinished = [f["path"] for f in info["files"] if not f["finalized"]]
    if unfinished:
        why.append("no summary/footer: " + ", ".join(unfinished))
    if info["truncated"]:
        why.append(f"{info['dropped_bytes']} bytes of an incomplete last record dropped")
    fix = "`jam bag recover` on its bag directory" if Path(info["path"]).is_file() else "`jam bag recover`"
    return f"NOT finalized ({'; '.join(why)}) - {fix} finalizes it"


def format_info(info: dict) -> str:
    """What `ros2 bag info` prints, and whether the bag is finalized."""
    lines = [f"Files:             {', '.join(f['path'] for f in info['files'])}",
             f"Bag size:          {_size(info['size'])}",
             f"Storage id:        {info['storage_identifier']}",
             f"ROS Distro:        {info.get('ros_distro') or '-'}",
             f"Duration:          {info['duration_ns'] / 1e9:.9f}s",
             f"Start:             {_time(info['start_ns'])}",
             f"End:               {_time(info['end_ns'])}",
             f"Messages:          {info['message_count']}",
             f"Status:            {_status(info)}"]
    for k, (name, t) in enumerate(info["topics"].items()):
        lines.append(f"{'Topic information: ' if k == 0 else ' ' * 19}Topic: {name} | Type: {t['type']} | "
                     f"Count: {t['count']} | Serialization Format: {t['serialization_format']}")
    return "\n".join(lines if info["topics"] else lines + ["Topic information: "])


def cmd_bag_info(args) -> int:
    try:
        info = bag_info(args.bag)
    except BagError as err:
        return _error(err)
    print(json.dumps(info) if args.json else format_info(info))
    return 0


def player_arguments(bag: str, rate: float = 1.0, topics: Optional[list] = None, clock: bool = False,
                     loop: bool = False, start_paused: bool = False, delay: float = 0.0,
                     wait_for_subscribers: int = 0) -> list:
    """The --ros-args of the player node for these settings."""
    params = {"bag": os.path.abspath(bag), "rate": float(rate), "clock": bool(clock), "loop": bool(loop),
              "start_paused": bool(start_paused), "delay": float(delay),
              "wait_for_subscribers": int(wait_for_subscribers)}
    if topics:
        params["topics"] = list(topics)
    out = ["--ros-args"]
    for name, value in params.items():
        out += ["-p", f"{name}:={json.dumps(value)}"]  # JSON is YAML to rcl's parameter parser, typed alike
    return out


def _installed_player() -> Optional[str]:
    """<prefix>/lib/jam_bag/player, as `ros2 run jam_bag player` runs it (None if not installed)."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix
        path = os.path.join(get_package_prefix("jam_bag"), "lib", "jam_bag", "player")
    except (ImportError, PackageNotFoundError, ValueError):
        return None
    return path if os.access(path, os.X_OK) else None


def cmd_bag_play(args) -> int:
    try:
        recorded = bag_info(args.bag)["topics"]  # fail early, with a clear message
    except BagError as err:
        return _error(err)
    absent = [t for t in args.topics or [] if "/" + t.lstrip("/") not in recorded]  # the player adds the slash
    if absent and len(absent) == len(args.topics):
        return _error(f"--topics: none of them is in the bag ({', '.join(absent)}); it holds {', '.join(recorded)}")
    if absent:
        print(f"jam bag: warning: --topics not in the bag, not played: {', '.join(absent)}", file=sys.stderr)
    if args.rate <= 0:
        return _error(f"--rate must be > 0, got {args.rate}")
    ros_args = player_arguments(args.bag, args.rate, args.topics, args.clock, args.loop, args.start_paused,
                                args.delay, args.wait_for_subscribers)
    exe = _installed_player() if args.subprocess else None
    if args.subprocess and not exe:
        return _error("--subprocess needs the installed player executable (lib/jam_bag/player on the ament "
                      "index; run scripts/setup.sh, or play in this process without --subprocess)")
    if exe:
        proc = subprocess.Popen([exe] + ros_args)
        try:
            return proc.wait()  # 130 when a signal stopped it part-way: it says how far it got
        except KeyboardInterrupt:  # Ctrl-C reaches the player too; a SIGINT sent to this process alone is passed on
            try:  # a terminal's Ctrl-C signalled both: a second SIGINT would stop the player's clean exit
                code = proc.wait(timeout=1.0)
            except subprocess.TimeoutExpired:
                proc.send_signal(signal.SIGINT)
                code = proc.wait()
            return code if code > 0 else 130  # the player's status; just done, or killed: jam's own 130
    from jam_bag.player import main as player_main
    return int(player_main(["player"] + ros_args) or 0)


def cmd_bag_recover(args) -> int:
    try:
        result = recover(args.bag)
    except BagError as err:
        return _error(err)
    if args.json:
        print(json.dumps(result))
    elif result["already_finalized"]:
        print(f"{result['path']}: already finalized ({result['message_count']} messages); nothing to do")
    else:
        print(f"{result['path']}: recovered {result['message_count']} messages "
              f"(rewrote {', '.join(result['rewritten']) or 'no files'}; "
              f"{result['dropped_bytes']} bytes of incomplete records dropped; originals kept as "
              f"{', '.join(result['kept']) or '-'}); metadata.yaml written")
    return 0


def add_bag_commands(subparsers) -> argparse.ArgumentParser:
    """Add `bag info|play|recover` to an argparse subparsers object; returns the `bag` parser."""
    bag = subparsers.add_parser("bag", help="rosbag2 bags: info, play, recover")
    sub = bag.add_subparsers(dest="bag_command", metavar="BAG_COMMAND", required=True)

    p = sub.add_parser("info", help="what is in a bag (like `ros2 bag info`)")
    p.add_argument("bag", metavar="BAG", help="bag directory (or .mcap file)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_bag_info)

    p = sub.add_parser("play", help="play a bag back on ROS 2 topics (like `ros2 bag play`)")
    p.add_argument("bag", metavar="BAG", help="bag directory (or .mcap file)")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1.0)")
    p.add_argument("--topics", nargs="+", default=None, metavar="TOPIC", help="only these topics")
    p.add_argument("--clock", action="store_true", help="publish /clock from the recorded times")
    p.add_argument("--loop", action="store_true", help="start over at the end")
    p.add_argument("--start-paused", action="store_true", help="start paused (~/pause, ~/resume services)")
    p.add_argument("--delay", type=float, default=0.0, help="seconds to wait before playing")
    p.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N",
                   help="wait (up to 10 s) for N subscribers on every topic before playing")
    p.add_argument("--subprocess", action="store_true",
                   help="run the installed `player` executable instead of playing in-process")
    p.set_defaults(func=cmd_bag_play)

    p = sub.add_parser("recover", help="finalize a bag whose recorder was killed (keeps every complete chunk)")
    p.add_argument("bag", metavar="BAG", help="bag directory")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_bag_recover)
    return bag


def main(argv=None) -> int:
    """Stand-alone entry: python -m jam_bag.cli bag info BAG."""
    parser = argparse.ArgumentParser(prog="jam")
    add_bag_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
