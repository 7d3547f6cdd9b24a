"""`jam report reliability --quick`: the checks that take seconds, run for real (two `jam up`
processes, the agent's acceptance rules, recover, the bounded latency window) and every bad input:
each must come out as expected, and the page must say so row by row."""
import pytest

from rosutil import ros_env

pytestmark = [pytest.mark.ros, pytest.mark.alone]  # timings


def test_quick_reliability_checks_all_pass_and_the_page_lists_them(tmp_path, monkeypatch):
    from jam_training.cli import main
    from jam_training.experiments import reliability

    monkeypatch.setattr(reliability, "fresh_domain", lambda: ros_env()["ROS_DOMAIN_ID"])  # the suite's domains

    assert main(["report", "reliability", "--quick", "--docs", str(tmp_path)]) == 0
    page = (tmp_path / "reliability.md").read_text()
    rows = [line for line in page.splitlines() if line.startswith("| ") and not line.startswith("| #")]
    assert len(rows) >= 15 and all(line.rstrip().endswith("| ok |") for line in rows), page
    for number in ("2", "6", "9", "10", "11"):
        assert any(line.startswith(f"| {number} |") for line in rows), number
    assert sum(line.startswith("| input |") for line in rows) >= 10
    assert "<tmp>" in page and "/tmp/jam_reliability_" not in page
