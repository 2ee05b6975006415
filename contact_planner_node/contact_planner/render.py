"""Storyboard of a contact plan: one panel per posture, seen from above and from behind.

``render <plan.json | bag.mcap> -o storyboard.png [--gif plan.gif]``

Each panel shows a posture in two orthographic views that share their horizontal axis (world
-y to the right, as seen from behind the robots, which face +x): the top view (looking down,
world +x up) and the back view (from -x, world +z up). Drawn: every link's collision
primitives (capsules, boxes, spheres, meshes as their convex hulls) by forward kinematics, the
object (orange), the environment (the floor as a grey band in the back view), the pads (red
and ringed where in contact, labelled with the contact id), the contact points, the resultant
force of each contact (green arrow from the patch, RENDER_FORCE_SCALE_M_PER_N = 0.03 m per N,
the force the pad applies on the object), the object's goal (green star) and, from the second
panel on, the object's previous place (dashed). The caption gives the posture's number,
contact set and transition, e.g. ``3: {C2}  transit (−C1)``; the contact added by a transfer
is labelled ``+C2``, the pad released by a transit is circled and labelled ``−C1``.

When the plan has motions, each panel also shows the motion that led to its posture: the
object's outline at a few instants (thin, brown) and the path of its origin through every
waypoint; ``--gif`` then animates the motions between the postures.

matplotlib with the Agg backend (no display needed); ``--gif`` uses Pillow.
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .motion_output import frames as motion_frames
from .motion_output import posed_result, state_at
from .visualization import PostureVisualizer

__all__ = ["render_storyboard", "storyboard_layout", "StoryboardLayout", "caption",
           "write_storyboard", "write_gif", "main", "RENDER_FORCE_SCALE_M_PER_N"]

RENDER_FORCE_SCALE_M_PER_N = 0.03

# view name -> (screen right, screen up, toward the viewer), world axes
VIEWS = {
    "top": (np.array([0.0, -1.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])),
    "back": (np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([-1.0, 0.0, 0.0])),
}

FILL = {
    "robot": "#c3c8d0",
    "pad": "#3a3a3f",
    "pad_active": "#e01b1b",
    "object": "#ff8c00",
    "environment": "#dcdcd6",
}
EDGE = {
    "robot": "#5d6470",
    "pad": "#111111",
    "pad_active": "#7a0000",
    "object": "#8a4600",
    "environment": "#b0b0a8",
}
FORCE_COLOR = "#0a9a2a"
POINT_COLOR = "#b00000"
GOAL_COLOR = "#10a030"
ADDED_COLOR = "#0a7a20"
REMOVED_COLOR = "#555555"
SWEEP_COLOR = "#b05a00"


def caption(index: int, posture: dict) -> str:
    """``<n>: {C1,C2}  transfer (+C2)`` (n from 1); the first posture is ``initial``."""
    contacts = "{" + ",".join(posture.get("contacts") or []) + "}"
    transition = posture.get("transition")
    changed = posture.get("changed_contact")
    if not transition:
        return f"{index + 1}: {contacts}  initial"
    sign = "+" if transition == "transfer" else "−"
    return f"{index + 1}: {contacts}  {transition} ({sign}{changed})"


@dataclass
class StoryboardLayout:
    """Where the panels are: ``panels`` = one entry per posture, in plan order."""
    n_postures: int
    columns: int
    rows: int
    panel_width_in: float
    top_height_in: float
    back_height_in: float
    panels: list = field(default_factory=list)     # dicts: index, row, column, caption, axes

    @property
    def n_panels(self) -> int:
        return len(self.panels)


def storyboard_layout(n_postures: int, extent_m=(2.0, 1.2, 1.5), *,
                      max_width_in: float = 24.0) -> StoryboardLayout:
    """The grid for ``n_postures`` panels of a scene of ``extent_m`` = (width along -y, depth
    along x, height along z) in metres: panels about 1.9 in per metre of scene (3.6 to 9.5 in),
    as many columns as fit in ``max_width_in`` (panels shrunk by at most a quarter to fit more),
    rows balanced."""
    width_m, depth_m, height_m = (max(float(v), 0.1) for v in extent_m)
    panel_width = min(9.5, max(3.6, 1.9 * width_m))
    n = max(n_postures, 1)
    # As many columns as fit when panels may shrink to 3/4 of their size, then fill the width.
    columns = max(1, min(n, int(max_width_in // max(3.6, 0.75 * panel_width))))
    rows = math.ceil(n / columns)
    columns = math.ceil(n / rows)                    # balance the rows
    panel_width = max(3.6, min(panel_width, (max_width_in - 0.18 * (columns - 1)) / columns))
    scale = panel_width / width_m
    layout = StoryboardLayout(n_postures, columns, rows, panel_width,
                              max(0.8, depth_m * scale), max(0.8, height_m * scale))
    for index in range(n_postures):
        layout.panels.append({"index": index, "row": index // columns,
                              "column": index % columns})
    return layout


# --- geometry helpers -----------------------------------------------------------------------------
def _project(points, view):
    right, up, _ = VIEWS[view]
    pts = np.atleast_2d(np.asarray(points, float))
    return np.stack([pts @ right, pts @ up], axis=1)


def _depth(point, view):
    return float(np.asarray(point, float) @ VIEWS[view][2])


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull (monotone chain) of 2-D points, counter-clockwise."""
    pts = sorted(set(map(tuple, np.round(points, 9))))
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def _stadium(a, b, r, n=14) -> np.ndarray:
    """Outline of the orthographic projection of a capsule: segment a-b (2-D) widened by r."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    length = float(np.hypot(*d))
    theta0 = math.atan2(d[1], d[0]) if length > 1e-9 else 0.0
    ang_b = np.linspace(theta0 - math.pi / 2, theta0 + math.pi / 2, n)
    ang_a = np.linspace(theta0 + math.pi / 2, theta0 + 3 * math.pi / 2, n)
    return np.vstack([b + r * np.stack([np.cos(ang_b), np.sin(ang_b)], 1),
                      a + r * np.stack([np.cos(ang_a), np.sin(ang_a)], 1)])


def _outline(shape, view) -> np.ndarray:
    if shape.type == "box":
        return _hull(_project(shape.box_corners(), view))
    if shape.type == "convex":
        return _hull(_project(shape.world_vertices(), view))
    if shape.type == "capsule":
        a, b = _project(np.array(shape.capsule_ends()), view)
        return _stadium(a, b, shape.size[0])
    c = _project(shape.position, view)[0]
    angles = np.linspace(0, 2 * math.pi, 28, endpoint=False)
    return c + shape.size[0] * np.stack([np.cos(angles), np.sin(angles)], 1)


# --- drawing --------------------------------------------------------------------------------------
def _draw_view(ax, scene, view, limits, *, previous_object=None, added=None, removed=None,
               entity_bases=None, sweep=None):
    from matplotlib.patches import FancyArrowPatch, Polygon

    (x0, x1), (y0, y1) = limits
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for spine in ax.spines.values():
        spine.set_color("#999999")
    ax.set_facecolor("#ffffff")

    # Environment first (background), then everything else from far to near.
    env = [s for s in scene.shapes if s.role == "environment"]
    rest = sorted((s for s in scene.shapes if s.role != "environment"),
                  key=lambda s: _depth(s.position, view))
    z = 1.0
    for shape in env:
        ax.add_patch(Polygon(_outline(shape, view), closed=True, facecolor=FILL["environment"],
                             edgecolor=EDGE["environment"], lw=0.6, zorder=0.5,
                             alpha=0.45 if view == "top" else 1.0))
    if sweep:
        for shape in sweep["outlines"]:
            ax.add_patch(Polygon(_outline(shape, view), closed=True, fill=False,
                                 edgecolor=SWEEP_COLOR, lw=0.6, alpha=0.55, zorder=0.8))
        for path in sweep["paths"]:
            p = _project(path, view)
            ax.plot(p[:, 0], p[:, 1], color=SWEEP_COLOR, lw=1.2, zorder=0.85)
    if previous_object:
        for shape in previous_object:
            ax.add_patch(Polygon(_outline(shape, view), closed=True, fill=False,
                                 edgecolor=FILL["object"], lw=1.0, ls=(0, (3, 2)),
                                 alpha=0.9, zorder=0.9))
    for shape in rest:
        z += 0.001
        lw = 0.9 if shape.role == "object" else 0.5
        ax.add_patch(Polygon(_outline(shape, view), closed=True, facecolor=FILL[shape.role],
                             edgecolor=EDGE[shape.role], lw=lw, zorder=z + (
                                 0.5 if shape.role in ("object", "pad_active") else 0.0)))
    top = z + 1.0
    span = max(x1 - x0, y1 - y0)
    for contact in scene.contacts:
        pts = _project(contact.points, view)
        ax.scatter(pts[:, 0], pts[:, 1], s=6, color=POINT_COLOR, zorder=top, linewidths=0)
        start3 = contact.patch_center
        end3 = start3 + contact.total_force * RENDER_FORCE_SCALE_M_PER_N
        start, end = _project(np.array([start3, end3]), view)
        if np.hypot(*(end - start)) > 0.01 * span:
            ax.add_patch(FancyArrowPatch(start, end, arrowstyle="-|>", mutation_scale=9,
                                         color=FORCE_COLOR, lw=1.6, zorder=top + 0.1))
        center2 = _project(start3, view)[0]
        ax.scatter([center2[0]], [center2[1]], s=150, facecolors="none",
                   edgecolors=FILL["pad_active"], linewidths=1.4, zorder=top + 0.05)
        label = ("+" if added == contact.id else "") + contact.id
        color = ADDED_COLOR if added == contact.id else "#9a0000"
        # Labels go above the pad in both views (toward the viewer's "up").
        ax.annotate(label, center2, xytext=(-7, 5), textcoords="offset points",
                    ha="right", va="bottom", fontsize=8, fontweight="bold", color=color,
                    zorder=top + 0.2,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.75))
    if removed is not None:
        center2 = _project(removed[1], view)[0]
        ax.scatter([center2[0]], [center2[1]], s=140, facecolors="none",
                   edgecolors=REMOVED_COLOR, linewidths=1.2, linestyle=(0, (2, 1.5)),
                   zorder=top + 0.3)
        ax.annotate("−" + removed[0], center2, xytext=(0, -11), textcoords="offset points",
                    ha="center", va="top", fontsize=8, color=REMOVED_COLOR, zorder=top + 0.3,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.75))
    if view == "back" and entity_bases:
        for name, base in entity_bases.items():
            p = _project(base, view)[0]
            ax.annotate(name, (p[0], y0), xytext=(0, 2), textcoords="offset points",
                        ha="center", va="bottom", fontsize=7, color="#666666", zorder=top)
    if scene.goal and scene.goal.get("position"):
        g = _project(scene.goal["position"], view)[0]
        ax.scatter([g[0]], [g[1]], marker="*", s=90, color=GOAL_COLOR, edgecolors="#044010",
                   linewidths=0.5, zorder=top + 0.4)


def _scene_limits(scenes, view, margin=0.12):
    lows, highs = [], []
    for scene in scenes:
        low, high = scene.bounds()
        lows.append(low)
        highs.append(high)
    low, high = np.min(lows, axis=0), np.max(highs, axis=0)
    corners = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1])
                        for z in (low[2], high[2])])
    if view == "back":  # show the floor line and a little below it
        corners = np.vstack([corners, [low[0], low[1], min(low[2], 0.0) - 0.08]])
    p = _project(corners, view)
    (x0, y0), (x1, y1) = p.min(axis=0), p.max(axis=0)
    return (x0 - margin, x1 + margin), (y0 - margin, y1 + margin)


def _panel_data(plan: dict, visualizer: PostureVisualizer):
    postures = plan.get("postures") or []
    scenes = [visualizer.scene(p["result"]) for p in postures]
    data = []
    for index, (posture, scene) in enumerate(zip(postures, scenes)):
        previous = scenes[index - 1] if index > 0 else None
        added = posture.get("changed_contact") if posture.get("transition") == "transfer" \
            else None
        removed = None
        if posture.get("transition") == "transit" and previous is not None:
            gone = next((c for c in previous.contacts
                         if c.id == posture.get("changed_contact")), None)
            if gone is not None:
                # where the released pad is now: its link's pad shape in this posture
                pad = next((s for s in scene.shapes if s.entity == gone.entity_a
                            and s.link == gone.link_a), None)
                removed = (gone.id, pad.position if pad is not None else gone.patch_center)
        prev_object = ([s for s in previous.shapes if s.role == "object"]
                       if previous is not None else None)
        bases = {name: np.asarray((e.get("base") or {}).get("position") or [0, 0, 0], float)
                 for name, e in (posture["result"].get("entities") or {}).items()
                 if e.get("kind") in ("fixed_robot", "floating_robot")}
        data.append(dict(posture=posture, scene=scene, added=added, removed=removed,
                         previous_object=prev_object, caption=caption(index, posture),
                         entity_bases=bases, sweep=_sweep(posture, postures[index - 1]
                                                          if index else None, visualizer)))
    return scenes, data


SWEEP_INSTANTS = 7


def _sweep(posture, parent, visualizer):
    """The motion that led to a posture, for its panel: the object's outline at a few instants
    and the path of its origin through every waypoint (None without a found motion)."""
    motion = (posture.get("result") or {}).get("motion")
    if parent is None or not isinstance(motion, dict) or motion.get("status") != "found":
        return None
    duration = float(motion.get("duration_s") or 0.0)
    outlines = []
    for i in range(1, SWEEP_INSTANTS - 1):
        joints, bases = state_at(motion, duration * i / (SWEEP_INSTANTS - 1))
        scene = visualizer.scene(posed_result(posture["result"], motion, joints, bases))
        outlines += [s for s in scene.shapes if s.role == "object"]
    paths = [np.array([p["position"] for p in body["poses"]], float)
             for body in motion.get("free_bodies") or []]
    return {"outlines": outlines, "paths": paths, "method": motion.get("method")}


def render_storyboard(plan: dict, model_dirs=None, *, title: str | None = None,
                      visualizer: PostureVisualizer | None = None, max_width_in: float = 24.0):
    """The storyboard figure of a plan and its :class:`StoryboardLayout` (Agg canvas)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    visualizer = visualizer or PostureVisualizer(model_dirs)
    scenes, data = _panel_data(plan, visualizer)
    n = len(data)
    if n:
        top_limits = _scene_limits(scenes, "top")
        back_limits = _scene_limits(scenes, "back")
        extent = (top_limits[0][1] - top_limits[0][0], top_limits[1][1] - top_limits[1][0],
                  back_limits[1][1] - back_limits[1][0])
    else:
        top_limits = back_limits = ((0, 1), (0, 1))
        extent = (2.0, 1.2, 1.5)
    layout = storyboard_layout(n, extent, max_width_in=max_width_in)

    caption_in, gap_in, header_in, left_in = 0.32, 0.28, 0.7, 0.35
    cell_h = caption_in + layout.top_height_in + 0.08 + layout.back_height_in
    fig_w = left_in + layout.columns * layout.panel_width_in + (layout.columns - 1) * 0.18 + 0.2
    legend_columns = max(2, min(8, int(fig_w // 2.0)))
    legend_rows = math.ceil(9 / legend_columns)
    footer_in = 0.3 + 0.24 * legend_rows
    fig_h = header_in + layout.rows * cell_h + (layout.rows - 1) * gap_in + footer_in
    fig = Figure(figsize=(fig_w, fig_h), dpi=100, facecolor="white")
    FigureCanvasAgg(fig)

    status = plan.get("status", "?")
    scenario = plan.get("scenario") or (
        plan["postures"][0]["result"].get("scenario", "") if n else "")
    heading = title or f"{scenario}: {plan.get('strategy', '')} plan, {status}, {n} postures"
    fig.text(0.5, 1 - 0.32 / fig_h, heading, ha="center", va="center", fontsize=13,
             fontweight="bold")

    for panel, item in zip(layout.panels, data):
        row, column = panel["row"], panel["column"]
        x_in = left_in + column * (layout.panel_width_in + 0.18)
        y_top_in = fig_h - header_in - row * (cell_h + gap_in) - caption_in
        top_ax = fig.add_axes([x_in / fig_w, (y_top_in - layout.top_height_in) / fig_h,
                               layout.panel_width_in / fig_w, layout.top_height_in / fig_h])
        back_y = y_top_in - layout.top_height_in - 0.08 - layout.back_height_in
        back_ax = fig.add_axes([x_in / fig_w, back_y / fig_h,
                                layout.panel_width_in / fig_w, layout.back_height_in / fig_h])
        for ax, view, limits in ((top_ax, "top", top_limits), (back_ax, "back", back_limits)):
            _draw_view(ax, item["scene"], view, limits, previous_object=item["previous_object"],
                       added=item["added"], removed=item["removed"],
                       entity_bases=item["entity_bases"], sweep=item["sweep"])
        top_ax.set_title(item["caption"], fontsize=11, fontweight="bold", loc="left", pad=4)
        if column == 0:
            top_ax.set_ylabel("top", fontsize=8, color="#555555")
            back_ax.set_ylabel("back", fontsize=8, color="#555555")
        panel.update(caption=item["caption"], axes=(top_ax, back_ax))

    handles = [
        Patch(facecolor=FILL["object"], edgecolor=EDGE["object"], label="object"),
        Patch(facecolor="none", edgecolor=FILL["object"], ls="--", label="object before"),
        Line2D([], [], ls="none", marker="s", mfc=FILL["pad_active"], mec=FILL["pad_active"],
               ms=5, label="pad in contact (ringed)"),
        Patch(facecolor=FILL["pad"], edgecolor=EDGE["pad"], label="free pad"),
        Patch(facecolor=FILL["robot"], edgecolor=EDGE["robot"], label="robot links"),
        Line2D([], [], color=FORCE_COLOR, lw=1.6, marker=">", markevery=[1],
               label=f"contact force ({RENDER_FORCE_SCALE_M_PER_N * 10:.1f} m = 10 N)"),
        Line2D([], [], ls="none", marker="o", mfc="none", mec=REMOVED_COLOR, ms=9,
               label="pad released"),
        Line2D([], [], ls="none", marker="*", color=GOAL_COLOR, ms=10, label="object goal"),
        Line2D([], [], color=SWEEP_COLOR, lw=1.2, label="object's motion (path, outlines)"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=legend_columns, fontsize=8,
               frameon=False, bbox_to_anchor=(0.5, 0.08 / fig_h), handlelength=1.6)
    return fig, layout


def write_storyboard(plan: dict, out_png, model_dirs=None, *, title=None, dpi: int = 110):
    fig, layout = render_storyboard(plan, model_dirs, title=title)
    Path(out_png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=dpi, facecolor="white")
    return layout


def write_gif(plan: dict, out_gif, model_dirs=None, *, frame_ms: int = 1200, dpi: int = 90,
              motion_fps: float = 4.0):
    """An animated GIF: each posture for frame_ms, and between two postures the motion that
    joins them (when the plan has motions), `motion_fps` frames per second of motion time
    (top and back view side by side)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from PIL import Image

    visualizer = PostureVisualizer(model_dirs)
    scenes, data = _panel_data(plan, visualizer)
    if not data:
        raise ValueError("the plan has no postures")
    top_limits, back_limits = _scene_limits(scenes, "top"), _scene_limits(scenes, "back")
    width = top_limits[0][1] - top_limits[0][0]
    scale = min(9.5, max(4.0, 1.9 * width)) / width
    top_w, top_h = width * scale, (top_limits[1][1] - top_limits[1][0]) * scale
    back_h = (back_limits[1][1] - back_limits[1][0]) * scale

    def frame(scene, title, item=None):
        fig_w, fig_h = 2 * top_w + 0.6, max(top_h, back_h) + 0.8
        fig = Figure(figsize=(fig_w, fig_h), dpi=dpi, facecolor="white")
        canvas = FigureCanvasAgg(fig)
        ax_top = fig.add_axes([0.2 / fig_w, 0.2 / fig_h, top_w / fig_w, top_h / fig_h])
        ax_back = fig.add_axes([(0.4 + top_w) / fig_w, 0.2 / fig_h, top_w / fig_w,
                                back_h / fig_h])
        extra = {} if item is None else dict(previous_object=item["previous_object"],
                                             added=item["added"], removed=item["removed"])
        _draw_view(ax_top, scene, "top", top_limits, **extra)
        _draw_view(ax_back, scene, "back", back_limits,
                   entity_bases=None if item is None else item["entity_bases"], **extra)
        fig.text(0.5, 1 - 0.3 / fig_h, title, ha="center", va="center", fontsize=12,
                 fontweight="bold")
        canvas.draw()
        return Image.fromarray(np.asarray(canvas.buffer_rgba())[:, :, :3].copy())

    motions = {}
    for k, _t, result, title in motion_frames(plan, motion_fps, max_frames_per_motion=40):
        motions.setdefault(k, []).append((visualizer.scene(result), title))
    images, durations = [], []
    for index, item in enumerate(data):
        for scene, title in motions.get(index, [])[1:-1]:
            images.append(frame(scene, title))
            durations.append(int(1000 / motion_fps))
        images.append(frame(item["scene"], item["caption"], item))
        durations.append(frame_ms)
    size = images[0].size
    images = [f if f.size == size else f.resize(size) for f in images]
    Path(out_gif).parent.mkdir(parents=True, exist_ok=True)
    images[0].save(out_gif, save_all=True, append_images=images[1:], duration=durations, loop=0,
                   optimize=True)
    return len(images)


def main(argv=None) -> int:
    from .recording.reader import load_plan_file

    parser = argparse.ArgumentParser(
        prog="render", description="Storyboard PNG (and optional GIF) of a contact plan.")
    parser.add_argument("plan", help="plan JSON (the planner's plan_json) or a recorded .mcap")
    parser.add_argument("-o", "--output", required=True, help="storyboard PNG to write")
    parser.add_argument("--gif", help="also write an animated GIF of the postures")
    parser.add_argument("--model-dir", action="append", dest="model_dirs",
                        help="model directory (repeatable; default: the repository's config/)")
    parser.add_argument("--title", help="heading (default: scenario, strategy, status)")
    parser.add_argument("--dpi", type=int, default=110)
    args = parser.parse_args(argv)
    try:
        plan = load_plan_file(args.plan)
    except (OSError, ValueError, LookupError) as exc:
        print(f"render: cannot read a plan from {args.plan}: {exc}", file=sys.stderr)
        return 2
    if not plan.get("postures"):
        print(f"render: {args.plan} has no postures (status {plan.get('status')})",
              file=sys.stderr)
        return 1
    layout = write_storyboard(plan, args.output, args.model_dirs, title=args.title, dpi=args.dpi)
    print(f"storyboard: {args.output} ({layout.n_panels} panels, {layout.columns} columns)")
    if args.gif:
        frames = write_gif(plan, args.gif, args.model_dirs)
        print(f"gif: {args.gif} ({frames} frames)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
