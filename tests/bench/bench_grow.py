"""Benchmark: 48 frames of a growing stone crack on the bunny (paper, Section 4). Prints JSON.

    .venv/bin/python tests/bench/bench_grow.py

Mapping runs once per sequence; the goal is geometry per frame (instancing + sweep + Boolean) at
most 1.3 times the Boolean alone. Ratios are measured in one run; absolute seconds are noisy.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_carve import stone_template, top_anchor  # noqa: E402

from pipeline.geometry.mesh_files import load_mesh  # noqa: E402
from pipeline.geometry.skeleton import map_pattern  # noqa: E402
from pipeline.stages.cracking import default_timing, grow  # noqa: E402

FRAMES = 48


def main() -> None:
    mesh = load_mesh(HERE.parent / "data" / "bunny00.off").mesh
    template = stone_template()
    scale = 0.25 * mesh.scale
    timing = default_timing(template, scale, None, 0.15)
    times = list(np.linspace(0.0, timing.end_time, FRAMES))
    anchor = top_anchor(mesh)
    started = time.perf_counter()
    map_pattern(mesh, template.pattern, anchor, np.array([1.0, 0.0, 0.0]), scale)
    map_once = time.perf_counter() - started
    started = time.perf_counter()
    frames = list(grow(mesh, timing, anchor, np.array([1.0, 0.0, 0.0]), scale, times))
    total = time.perf_counter() - started
    stages = {k: float(sum(f.seconds[k] for f in frames)) for k in ("instance", "sweep", "boolean", "total")}
    busy = [f for f in frames if f.seconds["boolean"] > 0]
    print(
        json.dumps(
            {
                "benchmark": "grow-bunny-stone",
                "frames": FRAMES,
                "pattern_nodes": template.pattern.node_count,
                "triangles_in": len(mesh.faces),
                "map_once_seconds": round(map_once, 3),
                "sequence_seconds": round(total, 3),
                "per_frame_seconds": round(total / FRAMES, 4),
                "stage_seconds": {k: round(v, 3) for k, v in stages.items()},
                "geometry_over_boolean": round(stages["total"] / stages["boolean"], 3),
                "per_frame_geometry_over_boolean_max": round(max(f.seconds["total"] / f.seconds["boolean"] for f in busy), 3),
                "triangles_out_last": frames[-1].cracked.triangle_count,
                "volume_monotonic": all(b.cracked.volume <= a.cracked.volume + 1e-12 for a, b in zip(frames, frames[1:])),
            }
        )
    )


if __name__ == "__main__":
    main()
