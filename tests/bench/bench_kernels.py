"""Kernels Dr.Jit compiles per frame of a sequence (issue 34, part 1): one compile per scene
structure is the goal, none with a warm kernel cache. Prints one JSON line per frame and a summary.

    .venv/bin/python tests/bench/bench_kernels.py [scene.toml] [frames A-B] [WxH]
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from pipeline.crack.atlas import Atlas  # noqa: E402
from pipeline.render.mitsuba_backend import MitsubaRenderer  # noqa: E402
from pipeline.render.variants import choose_variant  # noqa: E402
from pipeline.scene.loader import load_scene  # noqa: E402
from pipeline.stages.frames import frame_geometry, prepare  # noqa: E402
from pipeline.stages.sequence import frame_layers  # noqa: E402


def main() -> None:
    scene_path = Path(sys.argv[1]) if len(sys.argv) > 1 else REPO / "scenes" / "icefield.toml"
    first, last = (int(x) for x in (sys.argv[2] if len(sys.argv) > 2 else "0-11").split("-"))
    width, height = (int(x) for x in (sys.argv[3] if len(sys.argv) > 3 else "160x90").split("x"))
    variant = choose_variant("auto")
    scene = load_scene(scene_path, Atlas.default())
    prepared = prepare(scene)
    produced, _ = frame_layers(scene, denoised=True)
    renderer = MitsubaRenderer(scene, produced, variant, (width, height), 4)
    rows = []
    for number in range(first, last + 1):
        began = time.perf_counter()
        t = scene.frame_time(number)
        frame = renderer.render(frame_geometry(prepared, t), t, scene.frame_seed(number))
        rows.append(
            {
                "frame": number,
                "kernels": frame.kernels.launched,
                "compiled": frame.kernels.compiled,
                "from_disk": frame.kernels.from_disk,
                "compile_s": round(frame.kernels.compile_seconds, 3),
                "build_s": round(frame.build_seconds, 3),
                "render_s": round(frame.seconds, 3),
                "seconds": round(time.perf_counter() - began, 3),
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    renderer.close()
    print(
        json.dumps(
            {
                "scene": scene_path.name,
                "variant": variant,
                "frames": len(rows),
                "frames_that_compiled": sum(1 for r in rows if r["compiled"]),
                "compiled": sum(r["compiled"] for r in rows),
                "from_disk": sum(r["from_disk"] for r in rows),
            }
        )
    )


if __name__ == "__main__":
    main()
