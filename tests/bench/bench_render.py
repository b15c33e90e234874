"""Benchmark: rendering a scene sequence (issue 5). Prints JSON.

    .venv/bin/python tests/bench/bench_render.py [scene.toml] [frames]

Measures, per frame, the time spent outside ``mi.render`` (geometry, mesh updates, EXR writing)
against the render itself at the scene's settings, and the process's resident memory after 5 and
after 50 frames (the scene is loaded once; only meshes change).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from tempfile import TemporaryDirectory

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent


def resident_mib() -> float:
    with open("/proc/self/statm") as stream:
        pages = int(stream.read().split()[1])
    import os

    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def main(scene_path: Path, frames: int) -> None:
    sys.path.insert(0, str(REPO))
    from pipeline.render.mitsuba_backend import MitsubaRenderer
    from pipeline.render.variants import choose_variant
    from pipeline.scene.loader import load_scene
    from pipeline.stages.frames import frame_geometry, prepare
    from pipeline.stages.sequence import FrameWriter, output_path, release_free_memory

    scene = load_scene(scene_path)
    variant = choose_variant(scene.render.variant)
    prepared = prepare(scene)
    renderer = MitsubaRenderer(scene, scene.render.aovs, variant)
    first, last = scene.render.frames
    span = last - first + 1
    rows = []
    memory = {}
    with TemporaryDirectory() as out:
        writer = FrameWriter()
        loop_started = time.perf_counter()
        for k in range(frames):
            number = first + k % span  # loop over the scene's frames: crack sizes keep changing
            t = scene.frame_time(number)
            began = time.perf_counter()
            objects = frame_geometry(prepared, t)
            geometry = time.perf_counter() - began
            frame = renderer.render(objects, t, scene.frame_seed(number))
            wrote = time.perf_counter()
            writer.submit(
                number, output_path(scene, Path(out), number), {"beauty": frame.beauty, **frame.layers}, {"frame": number}
            )
            release_free_memory()  # as render_sequence does after every frame
            total = time.perf_counter() - began
            rows.append(
                {
                    "render": frame.seconds,
                    "outside": total - frame.seconds,
                    "geometry": geometry,
                    "write": time.perf_counter() - wrote,
                }
            )
            if k + 1 in (5, 25, frames):
                memory[k + 1] = resident_mib()
        writer.close()
        wall = time.perf_counter() - loop_started
    steady = rows[1:]  # the first frame pays kernel compilation
    render = sum(r["render"] for r in steady)
    outside = sum(r["outside"] for r in steady)
    print(
        json.dumps(
            {
                "benchmark": "render",
                "scene": scene.name,
                "variant": variant,
                "frames": frames,
                "resolution": list(scene.render.resolution),
                "spp": scene.render.spp,
                "render_seconds_per_frame": round(render / len(steady), 4),
                "outside_render_seconds_per_frame": round(outside / len(steady), 4),
                "geometry_seconds_per_frame": round(sum(r["geometry"] for r in steady) / len(steady), 4),
                "outside_over_render": round(outside / render, 4),
                "wall_seconds_per_frame_incl_writes": round(wall / frames, 4),
                "first_frame_render_seconds": round(rows[0]["render"], 3),
                "resident_mib_after_5": round(memory[5], 1),
                "resident_mib_after_25": round(memory.get(25, 0.0), 1),
                f"resident_mib_after_{frames}": round(memory[frames], 1),
                "memory_growth": round(memory[frames] / memory[5] - 1.0, 4),
            }
        )
    )


if __name__ == "__main__":
    main(
        Path(sys.argv[1]) if len(sys.argv) > 1 else REPO / "scenes" / "icefield.toml",
        int(sys.argv[2]) if len(sys.argv) > 2 else 50,
    )
