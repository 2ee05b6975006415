"""End-to-end tests: markers (fixtures live in tests/support/ros_harness.py and the modules)."""


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "slow: plans that take tens of seconds (still part of the default run)")
