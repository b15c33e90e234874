"""Rendering a wedge: each variation of :mod:`pipeline.scene.wedge` into its own folder, one stage
cache for all, and a labelled contact sheet (rows: variations, columns: frames)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from pipeline.crack.atlas import Atlas
from pipeline.preview import contact_sheet, view_rgb, write_png
from pipeline.render.exr import read_exr
from pipeline.scene.model import SceneError
from pipeline.scene.wedge import Variation
from pipeline.stages.cache import StageCache
from pipeline.stages.graph import SceneGraph
from pipeline.stages.request import RenderRequest
from pipeline.stages.sequence import render_sequence


def validate_variations(variations: Sequence[Variation], atlas: Atlas, cache: StageCache) -> None:
    """The render's own geometry preparation for every variation, before any renders.

    Raises:
        SceneError: every problem of every variation at once.
    """
    problems: list[str] = []
    for variation in variations:
        try:
            SceneGraph(variation.scene, atlas, cache).validate()
        except SceneError as error:
            problems.extend(f"{line} (wedge {variation.label})" for line in error.problems)
    if problems:
        raise SceneError(problems)


def render_wedge(
    variations: Sequence[Variation],
    request: RenderRequest,
    atlas: Atlas,
    cache: StageCache,
    progress: Callable[[int, int, str], None] | None = None,
) -> dict:
    """Render every variation's frames into ``request.out_dir/<NN>_<label>/`` and write
    ``request.out_dir/wedge.png``.

    Returns:
        The summary: per variation its settings, folder and seconds; the sheet's path; the
        cache's hits and misses over the whole wedge.
    """
    out_dir, frames = request.out_dir, request.frames
    out_dir = Path(out_dir)
    started = time.perf_counter()
    results = []
    pictures, labels = [], []
    for done, variation in enumerate(variations, start=1):
        folder = out_dir / variation.folder_name
        began = time.perf_counter()
        summary = render_sequence(variation.scene, dataclasses.replace(request, out_dir=folder), atlas, cache)
        if summary.failed:
            raise SceneError([f"wedge {variation.label}: frame {frame} failed: {message}" for frame, message in summary.failed])
        for path in summary.paths:
            channels, header = read_exr(path)
            rgb = np.stack([channels[c] for c in ("R", "G", "B")], axis=-1)
            pictures.append(view_rgb(rgb))
            labels.append(variation.short_label + (f" | frame {header.get('frame')}" if frames[1] > frames[0] else ""))
        results.append(
            {
                "variation": variation.index,
                "settings": {k: v for k, v in variation.settings},
                "output": str(folder),
                "frames": len(summary.paths),
                "rendered": len(summary.rendered),
                "skipped": len(summary.skipped),
                "seconds": round(time.perf_counter() - began, 3),
            }
        )
        if progress:
            progress(done, len(variations), f"{variation.label}: {len(summary.paths)} frame(s)")
    columns = frames[1] - frames[0] + 1
    sheet = out_dir / "wedge.png"
    write_png(sheet, contact_sheet(pictures, labels, columns if columns > 1 else None))
    return {
        "command": "wedge",
        "output": str(out_dir),
        "sheet": str(sheet),
        "variations": results,
        "cache": cache.stats.as_dict(),
        "seconds": round(time.perf_counter() - started, 3),
    }
