#!/usr/bin/env python3
"""Copy the parts of example-robot-data that the scenarios use from the installed wheel.

    .venv/bin/python config/example-robot-data/update_from_wheel.py          # copy / refresh
    .venv/bin/python config/example-robot-data/update_from_wheel.py --check  # exit 1 if different

example-robot-data (PyPI `example-robot-data`, a cmeel wheel, pinned in requirements.txt)
installs its robots under <site-packages>/cmeel.prefix/share/example-robot-data/robots/. Its
URDFs name their meshes `package://example-robot-data/robots/<robot>/meshes/...`. This folder
mirrors that layout (config/example-robot-data/robots/...), so that with `config` as a model
directory the URIs resolve inside it. Only the URDFs, the SRDFs, the collision meshes and the
licence files are copied (2.4 MB); the visual meshes (tens of MB) are not, because the posture
generator reads collision geometry only. The copies are byte-identical to the wheel's
(tests/unit/test_scenario_files.py checks it when the wheel is installed).
"""
import filecmp
import shutil
import sys
import sysconfig
from pathlib import Path

HERE = Path(__file__).resolve().parent
FILES = [
    "robots/panda_description/LICENSE",
    "robots/panda_description/README.md",
    "robots/panda_description/urdf/panda.urdf",
    *[f"robots/panda_description/meshes/collision/{n}.stl"
      for n in ("link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7", "hand")],
    "robots/ur_description/README.md",
    "robots/ur_description/urdf/ur5_robot.urdf",
    *[f"robots/ur_description/meshes/ur5/collision/{n}.stl"
      for n in ("base", "shoulder", "upperarm", "forearm", "wrist1", "wrist2", "wrist3")],
    "robots/talos_data/README.md",
    "robots/talos_data/robots/talos_reduced_box.urdf",
    "robots/talos_data/srdf/talos.srdf",
    *[f"robots/talos_data/meshes/{n}" for n in (
        *(f"arm/arm_{k}_collision.STL" for k in range(1, 8)),
        *(f"gripper/{part}_collision.STL" for part in (
            "base_link", "fingertip", "gripper_motor_double", "gripper_motor_single",
            "inner_double", "inner_single")),
        "head/head_1_collision.stl", "head/head_2_collision.stl",
        "torso/base_link_collision.STL", "torso/torso_1.STL", "torso/torso_2_collision.STL",
        *(f"v2/{part}_collision.stl" for part in ("ankle_Y", "hip_x", "hip_y", "hip_z", "knee")))],
    "robots/baxter_description/LICENSE",
    "robots/baxter_description/README.md",
    "robots/baxter_description/urdf/baxter.urdf",
    "robots/baxter_description/srdf/baxter_manipulation.srdf",
    "robots/baxter_description/meshes/base/pedestal_link_collision.DAE",
    "robots/baxter_description/meshes/torso/base_link_collision.DAE",
]


def wheel_root() -> Path:
    return Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data"


def main(argv) -> int:
    source = wheel_root()
    if not source.is_dir():
        print(f"example-robot-data is not installed ({source} missing): "
              "pip install -r requirements.txt", file=sys.stderr)
        return 2
    check = "--check" in argv
    differing = []
    for relative in FILES:
        src, dst = source / relative, HERE / relative
        if dst.is_file() and filecmp.cmp(src, dst, shallow=False):
            continue
        differing.append(relative)
        if not check:
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, dst)
    if check:
        for relative in differing:
            print(f"differs from the wheel: {relative}", file=sys.stderr)
        return 1 if differing else 0
    print(f"{len(differing)} of {len(FILES)} files copied from {source}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
