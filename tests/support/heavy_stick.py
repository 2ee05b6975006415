"""A shipped scenario with a heavier stick, inline (for postures near the arms' torque limits)."""
from __future__ import annotations

from pathlib import Path

import yaml

CONFIG = Path(__file__).resolve().parents[2] / "config"


def heavy_stick_system(scenario: str, mass: float) -> dict:
    """The scenario inline, its stick `mass` kg (inertia scaled with it, as bench_verdicts
    does); named after the scenario and the mass."""
    system = yaml.safe_load((CONFIG / "scenarios" / f"{scenario}.yaml").read_text(encoding="utf-8"))
    xml = (CONFIG / "objects" / "stick.urdf").read_text(encoding="utf-8")
    assert '<mass value="1"/>' in xml
    xml = xml.replace('<mass value="1"/>', f'<mass value="{mass:g}"/>')
    for axis in ("ixx", "iyy", "izz"):
        start = xml.index(f'{axis}="') + len(axis) + 2
        end = xml.index('"', start)
        xml = xml[:start] + f"{float(xml[start:end]) * mass:.9g}" + xml[end:]
    system["entities"]["stick"]["model"] = {"urdf": xml}
    system["name"] = f"{scenario}_{mass:g}kg"
    return system
