"""The project's Fast DDS defaults (jam_interfaces/dds/fastdds_profiles.xml): env.sh points every
process at the installed copy, the copy is current, and the Fast DDS of this machine loads it
without an XML error. What it buys is measured by `jam bench ros` (docs/benchmarks.md)."""
from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from rosutil import ros_env

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "jam_interfaces" / "dds" / "fastdds_profiles.xml"
NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_env_points_at_the_installed_current_profile():
    installed = Path(os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"])
    assert installed.is_file(), installed
    assert installed.parts[-3:] == ("jam_interfaces", "dds", "fastdds_profiles.xml")
    assert installed.read_bytes() == SOURCE.read_bytes(), "stale install: run scripts/setup.sh"


def test_the_default_writer_profile_suppresses_nacks_briefly():
    root = ET.parse(SOURCE).getroot()
    writers = [w for w in root.iterfind("f:profiles/f:data_writer", NS) if w.get("is_default_profile") == "true"]
    assert len(writers) == 1
    duration = writers[0].find("f:times/f:nackSupressionDuration", NS)
    seconds = int(duration.findtext("f:sec", "0", NS)) + int(duration.findtext("f:nanosec", "0", NS)) * 1e-9
    assert 0 < seconds <= 0.1  # long enough to keep the timer armed, far below the 3 s heartbeat


def test_fast_dds_loads_the_profile_without_an_error(tmp_path):
    code = ("import rclpy; rclpy.init(); n = rclpy.create_node('profile_probe'); "
            "n.create_publisher(__import__('std_msgs.msg').msg.String, 'probe', 10); print('created')")
    env = ros_env()
    ok = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and "created" in ok.stdout, ok.stderr
    assert "XMLPARSER" not in ok.stdout + ok.stderr, ok.stdout  # Fast DDS logs its errors to stdout
    # the check can fail: a malformed profile is reported
    bad = tmp_path / "bad.xml"
    bad.write_text(SOURCE.read_text().replace("</profiles>", "<profiles>"))
    broken = subprocess.run([sys.executable, "-c", code], env=env | {"FASTRTPS_DEFAULT_PROFILES_FILE": str(bad)},
                            capture_output=True, text=True, timeout=60)
    assert "XMLPARSER" in broken.stdout + broken.stderr
