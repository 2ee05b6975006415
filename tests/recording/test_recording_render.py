"""Storyboards: one panel (top and back view) per posture, captioned; PNG and GIF files."""
import copy

import pytest
from PIL import Image
from recording_helpers import MODEL_DIRS, build_sample_bag

from contact_planner import render


def _plan_with(sample_plan, n):
    """The sample plan with n postures (its own, repeated when more are asked for)."""
    plan = copy.deepcopy(sample_plan)
    postures = plan["postures"]
    while len(postures) < n:
        postures.append(copy.deepcopy(postures[len(postures) % 3]))
    plan["postures"] = postures[:n]
    return plan


def test_captions():
    assert render.caption(0, {"contacts": ["C1"], "transition": None}) == "1: {C1}  initial"
    assert render.caption(1, {"contacts": ["C1", "C2"], "transition": "transfer",
                              "changed_contact": "C2"}) == "2: {C1,C2}  transfer (+C2)"
    assert render.caption(2, {"contacts": ["C2"], "transition": "transit",
                              "changed_contact": "C1"}) == "3: {C2}  transit (−C1)"


@pytest.mark.parametrize("n", [1, 3, 7])
def test_layout_has_one_panel_per_posture(n):
    layout = render.storyboard_layout(n, (5.0, 1.4, 1.6))
    assert layout.n_panels == n
    assert layout.columns * layout.rows >= n > (layout.rows - 1) * layout.columns
    assert {(p["row"], p["column"]) for p in layout.panels}.__len__() == n
    assert layout.columns * layout.panel_width_in <= 24.0 + 1e-9


def test_storyboard_png(tmp_path, sample_plan):
    assert len(sample_plan["postures"]) >= 3
    fig, layout = render.render_storyboard(sample_plan, MODEL_DIRS)
    assert layout.n_panels == len(sample_plan["postures"])
    axes = [ax for panel in layout.panels for ax in panel["axes"]]
    assert len(axes) == 2 * layout.n_panels and set(axes) <= set(fig.axes)
    assert [p["caption"] for p in layout.panels] == [
        "1: {C1}  initial", "2: {C1,C2}  transfer (+C2)", "3: {C2}  transit (−C1)"]
    for panel in layout.panels:
        top, back = panel["axes"]
        assert top.get_title(loc="left") == panel["caption"]
        assert len(top.patches) > 20 and len(back.patches) > 20   # links, object, floor, ...
    out = tmp_path / "board.png"
    assert render.main([str(_write_plan(tmp_path, sample_plan)), "-o", str(out)]) == 0
    with Image.open(out) as image:
        width, height = image.size
        assert 800 <= width <= 4000 and 300 <= height <= 4000
        colors = image.convert("RGB").getcolors(maxcolors=1 << 20)
        assert len(colors) > 50                                   # not a blank page


def test_storyboard_of_seven_postures_wraps(sample_plan):
    plan = _plan_with(sample_plan, 7)
    fig, layout = render.render_storyboard(plan, MODEL_DIRS)
    assert layout.n_panels == 7 and layout.rows >= 2
    width, height = fig.get_size_inches()
    assert width <= 25 and height <= 40


def test_storyboard_and_gif_from_a_bag(tmp_path, sample_plan):
    bag, _ = build_sample_bag(tmp_path, sample_plan)
    png, gif = tmp_path / "from_bag.png", tmp_path / "from_bag.gif"
    assert render.main([str(bag), "-o", str(png), "--gif", str(gif)]) == 0
    assert png.stat().st_size > 10_000
    with Image.open(gif) as image:
        assert image.n_frames == len(sample_plan["postures"])


def test_plan_without_postures_is_an_error(tmp_path):
    path = _write_plan(tmp_path, {"status": "initial_infeasible", "postures": []})
    assert render.main([str(path), "-o", str(tmp_path / "x.png")]) == 1
    assert render.main([str(tmp_path / "missing.json"), "-o", str(tmp_path / "x.png")]) == 2


def _write_plan(tmp_path, plan):
    import json

    path = tmp_path / "plan.json"
    path.write_text(json.dumps(plan))
    return path
