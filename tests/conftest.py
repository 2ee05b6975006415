"""Make the cores and the test support importable from a checkout, without a colcon build."""
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
for path in (REPO, REPO / "posture_generator_node", REPO / "contact_planner_node"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))
