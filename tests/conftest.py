"""Make the cores and the test support importable from a checkout, without a colcon build;
claim the session's private ROS domain before any test runs (tests/support/ros_domain.py)."""
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
for path in (REPO, REPO / "posture_generator_node", REPO / "contact_planner_node"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "slow: tests that take tens of seconds (still part of the default run)")


def pytest_sessionstart(session):
    from tests.support.ros_harness import test_domain_id
    session.config._contact_planning_domain = test_domain_id()


def pytest_report_header(config):
    domain = getattr(config, "_contact_planning_domain", None)
    return [f"ROS_DOMAIN_ID {domain} (private: locked, checked empty)"] if domain is not None else []


def pytest_terminal_summary(terminalreporter):
    """What each rerun test failed with first: scripts/test.sh reruns tests that lose a DDS race,
    and pytest-rerunfailures names them only ("R"), so a race a rerun absorbed left nothing to
    diagnose it by."""
    reruns = terminalreporter.stats.get("rerun", [])
    if not reruns:
        return
    terminalreporter.section("reruns: what the earlier tries failed with")
    for report in reruns:
        terminalreporter.write_line(f"{report.nodeid} ({report.when}):")
        for line in report.longreprtext.splitlines()[-30:]:
            terminalreporter.write_line("    " + line)
