"""Fixtures of the recording tests (helpers in recording_helpers.py)."""
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
for path in (HERE, REPO / "contact_planner_node", REPO / "posture_generator_node"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

from recording_helpers import build_sample_bag, load_sample_plan  # noqa: E402


@pytest.fixture(scope="session")
def sample_plan():
    return load_sample_plan()


@pytest.fixture(scope="module")
def sample_bag(tmp_path_factory, sample_plan):
    """(path, expected) of a representative planning bag, recorded once per module."""
    return build_sample_bag(tmp_path_factory.mktemp("bag"), sample_plan)
