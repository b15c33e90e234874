"""Pictures of templates for people: the 2D pattern and its profile curves (``crackle atlas show``)."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # no display on render farms; must precede pyplot

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from pipeline.atomic import write_atomically  # noqa: E402
from pipeline.crack.template import CrackTemplate  # noqa: E402


def _profile_samples(template: CrackTemplate, count: int = 4) -> list[tuple[str, int]]:
    """Nodes whose profiles to draw: the root, then nodes spread by distance from it."""
    distance = template.pattern.distances_from(0)
    order = np.argsort(distance, kind="stable")
    picks = [int(order[int(round(q * (len(order) - 1)))]) for q in np.linspace(0, 1, count)]
    labels = []
    for i, node in enumerate(dict.fromkeys(picks)):
        label = "root" if node == 0 else f"node {node} ({template.pattern.node_kind(node)}, d={distance[node]:.2f})"
        labels.append((label, node))
    return labels


def draw_template(template: CrackTemplate, path: Path) -> Path:
    """Draw ``template`` to a PNG at ``path`` (written atomically) and return the path (see
    :func:`template_png`)."""
    write_atomically(Path(path), template_png(template))
    return Path(path)


def template_png(template: CrackTemplate, dpi: int = 110) -> bytes:
    """``template`` drawn as PNG bytes, ``dpi`` dots per inch of a 13 x 6.2 inch figure.

    Left: the pattern laid out in the plane (tree arcs solid, closing arcs orange, nodes coloured
    by kind, the root starred). Right: profile curves at a few nodes, spline and control points,
    with their width and depth.
    """
    pattern = template.pattern
    positions = pattern.positions
    figure, (ax_pattern, ax_profile) = plt.subplots(1, 2, figsize=(13, 6.2), gridspec_kw={"width_ratios": [1.15, 1]})
    tree = [(positions[a.tail], positions[a.head]) for a in pattern.arcs if not a.closing]
    closing = [(positions[a.tail], positions[a.head]) for a in pattern.arcs if a.closing]
    ax_pattern.add_collection(LineCollection(tree, colors="#1f3b57", linewidths=1.1, label=f"tree arcs ({len(tree)})"))
    if closing:
        ax_pattern.add_collection(
            LineCollection(closing, colors="#e07b00", linewidths=1.6, label=f"closing arcs ({len(closing)})")
        )
    degrees = pattern.degrees
    for kind, mask, colour, size in (("leaf", degrees == 1, "#2a9d8f", 10), ("n-ary", degrees > 2, "#c1121f", 18)):
        if mask.any():
            ax_pattern.scatter(
                positions[mask, 0], positions[mask, 1], s=size, c=colour, zorder=3, label=f"{kind} nodes ({int(mask.sum())})"
            )
    ax_pattern.scatter([0], [0], marker="*", s=220, c="gold", edgecolors="black", zorder=4, label="root")
    ax_pattern.annotate("", xy=(0.25, 0), xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "gray"})
    ax_pattern.set_aspect("equal")
    ax_pattern.autoscale()
    ax_pattern.margins(0.05)
    ax_pattern.grid(alpha=0.25)
    ax_pattern.legend(loc="upper left", fontsize=8, framealpha=0.85)
    ax_pattern.set_title(
        f"{template.key}: {pattern.node_count} nodes, {pattern.arc_count} arcs\n{template.description}", fontsize=10
    )
    ax_pattern.set_xlabel("pattern units (reference direction →)")

    for label, node in _profile_samples(template):
        curve = template.profiles[node].curves[0]
        if curve.is_point:
            ax_profile.scatter(*curve.points[0], marker="x", label=f"{label}: single point")
            continue
        line = curve.polyline()
        if curve.closed:
            line = np.vstack([line, line[:1]])
        (drawn,) = ax_profile.plot(
            line[:, 0],
            line[:, 1],
            lw=1.4,
            label=f"{label}: width {curve.width:.3g}, depth {curve.depth:.3g}, r {curve.radius:.3g}",
        )
        ax_profile.scatter(curve.points[:, 0], curve.points[:, 1], s=14, color=drawn.get_color(), zorder=3)
    ax_profile.axhline(0.0, color="gray", lw=0.8, ls="--")
    ax_profile.text(0.01, 0.01, "surface (v = 0)", transform=ax_profile.transAxes, fontsize=8, color="gray")
    ax_profile.invert_yaxis()  # depth grows downwards, into the object
    ax_profile.set_xlabel("u: across the crack")
    ax_profile.set_ylabel("v: depth into the surface")
    ax_profile.grid(alpha=0.25)
    ax_profile.legend(fontsize=7, loc="lower center")
    ax_profile.set_title("profile curves (axes scaled independently)", fontsize=10)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi)
    plt.close(figure)
    return buffer.getvalue()
