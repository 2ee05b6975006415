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
