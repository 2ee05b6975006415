"""Recording faults (issue 19, item 4): with recording_dir read-only or full, plans are still
answered, with their plan, and the plan's recording says that and why (recording.error); no
unfinished bag is left; the planner warns at start-up, naming the parameter; once the disk has
room again, the next plan is recorded.

The directories are small tmpfs mounts where this runs as root and may mount (a read-only one,
and one that fills up during the plan); otherwise a directory made read-only with chmod (not for
root, whom permissions do not stop), and the full disk is skipped. tests/unit/test_plan_output.py
covers the same faults without mounting, with a file that refuses writes.
"""
from __future__ import annotations

import os
import shutil
import subprocess

import pytest

from contact_planner.recording import is_finished
from tests.robustness.helpers import plan
from tests.support.verify_posture import validate_json

S1 = "seed_s1_one_platform"
S1_PLAN = [["C1"], ["C1", "C2"], ["C2"]]


def _mount_tmpfs(path, options) -> bool:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)],
                          capture_output=True, text=True)
    return done.returncode == 0


def _unmount(path):
    subprocess.run(["umount", str(path)], capture_output=True)


@pytest.fixture
def read_only_dir(tmp_path):
    path = tmp_path / "read_only"
    path.mkdir()
    if _mount_tmpfs(path, "size=1m,ro"):
        yield path
        _unmount(path)
    elif os.geteuid() != 0:
        path.chmod(0o555)
        yield path
        path.chmod(0o755)
    else:
        pytest.skip("root that cannot mount a tmpfs: no directory refuses root's writes")


@pytest.fixture
def nearly_full_dir(tmp_path):
    """A 1 MB tmpfs filled but for ROOM bytes: the start-up check and a bag's first chunks fit,
    the rest of a plan's bag does not."""
    path = tmp_path / "full"
    path.mkdir()
    if not _mount_tmpfs(path, "size=1m"):
        pytest.skip("a full disk needs a tmpfs (root that may mount)")
    room = 24 * 1024
    stats = os.statvfs(path)
    filler = path / "filler"
    with open(filler, "wb") as stream:
        stream.write(b"\0" * (stats.f_bavail * stats.f_frsize - room))
    yield path, filler
    _unmount(path)


def _bags(directory):
    return sorted(p for p in directory.iterdir() if p.suffix == ".mcap")


def _plan_with(ros_client, nodes, name, recording_dir, rid):
    generator = f"posture_generator_{name}"
    _, planner = nodes(generators=(generator,), planner=f"contact_planner_{name}",
                       planner_overrides={"recording_dir": str(recording_dir),
                                          "posture_services": [f"/{generator}/solve_posture"]})
    response, plan_dict = plan(ros_client, f"/contact_planner_{name}/plan_contacts",
                               {"scenario": S1, "strategy": "greedy", "request_id": rid},
                               timeout=300)
    assert response.success, response.message
    validate_json(plan_dict, "plan")
    assert plan_dict["status"] == "goal_reached", plan_dict["message"]
    assert [p["contacts"] for p in plan_dict["postures"]] == S1_PLAN
    return planner, plan_dict


def test_a_read_only_recording_dir_still_answers_plans(ros_client, nodes, read_only_dir):
    planner, plan_dict = _plan_with(ros_client, nodes, "read_only", read_only_dir, "rec-ro")
    recording = plan_dict["recording"]
    assert recording["path"] is None, recording
    assert recording["error"].startswith(f"cannot create a bag in recording_dir {read_only_dir}")
    assert "Read-only file system" in recording["error"] or \
        "Permission denied" in recording["error"], recording
    assert _bags(read_only_dir) == []
    # said at start-up, naming the parameter
    log = planner.log_text()
    assert f"recording_dir {read_only_dir} cannot be written" in log, log[-3000:]
    assert "set the parameter recording_dir to a writable directory" in log


def test_a_disk_that_fills_during_a_plan_still_answers_it(ros_client, nodes, nearly_full_dir):
    directory, filler = nearly_full_dir
    planner, plan_dict = _plan_with(ros_client, nodes, "full", directory, "rec-full")
    recording = plan_dict["recording"]
    assert recording["path"] is None, recording
    assert "No space left on device" in recording["error"], recording
    assert "the unfinished bag was removed" in recording["error"]
    assert _bags(directory) == []  # neither the partial bag nor an empty one is left
    assert planner.alive()
    # room again: the next plan is recorded, in a finished bag
    filler.unlink()
    response, again = plan(ros_client, "/contact_planner_full/plan_contacts",
                           {"scenario": S1, "strategy": "greedy", "request_id": "rec-full-2"},
                           timeout=300)
    assert response.success and again["status"] == "goal_reached", response.message
    assert set(again["recording"]) == {"path"} and is_finished(again["recording"]["path"])
    assert _bags(directory) == [directory / os.path.basename(again["recording"]["path"])]
