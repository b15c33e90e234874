"""Kernels Dr.Jit compiles per frame of a sequence (issue 34, part 1): one compile per scene
structure is the goal, none with a warm kernel cache. Prints one JSON line per frame and a summary.

    .venv/bin/python tests/bench/bench_kernels.py [scene.toml] [frames A-B] [WxH]
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from pipeline.crack.atlas import Atlas  # noqa: E402
from pipeline.render.variants import choose_variant  # noqa: E402
from pipeline.scene.loader import load_scene  # noqa: E402
from pipeline.stages.request import RenderRequest  # noqa: E402
from pipeline.stages.sequence import render_sequence  # noqa: E402


def main() -> None:
    scene_path = Path(sys.argv[1]) if len(sys.argv) > 1 else REPO / "scenes" / "icefield.toml"
    first, last = (int(x) for x in (sys.argv[2] if len(sys.argv) > 2 else "0-11").split("-"))
    width, height = (int(x) for x in (sys.argv[3] if len(sys.argv) > 3 else "160x90").split("x"))
    variant = choose_variant("auto")
    import drjit as dr

    dr.set_flag(dr.JitFlag.KernelHistory, True)
    rows = []
    started = [time.perf_counter()]

    def progress(done: int, total: int, message: str) -> None:
        history = dr.kernel_history()
        jit = [k for k in history if str(k.get("type")).endswith("JIT")]
        compiled = [k for k in jit if not k.get("cache_hit") and not k.get("cache_disk")]
        from_disk = [k for k in jit if k.get("cache_disk")]
        now = time.perf_counter()
        rows.append(
            {
                "frame": first + done - 1,
                "kernels": len(jit),
                "compiled": len(compiled),
                "from_disk": len(from_disk),
                "codegen_s": round(sum(k.get("codegen_time", 0.0) for k in compiled) / 1000, 3),
                "backend_s": round(sum(k.get("backend_time", 0.0) for k in compiled + from_disk) / 1000, 3),
                "seconds": round(now - started[0], 3),
            }
        )
        started[0] = now
        print(json.dumps(rows[-1]), flush=True)

    scene = load_scene(scene_path, Atlas.default())
    with tempfile.TemporaryDirectory() as folder:
        render_sequence(
            scene, RenderRequest((first, last), Path(folder), variant, (width, height), 4), Atlas.default(), progress=progress
        )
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
