"""Benchmark: the stage cache, resuming and the farm (issue 11). Prints one JSON line per run and a summary.

    .venv/bin/python tests/bench/bench_pipeline.py [scene.toml] [--frames A-B]

Each run is ``crackle render --json`` in its own process (as a user or a farm runs it), on a
fresh cache folder under renders/bench/pipeline/:

* ``cold``: empty cache, empty output folder;
* ``rerun``: the same command again, every frame present (goal: at most 2 % of cold);
* ``camera``: the scene with another field of view, into another folder (goal: geometry at most
  5 % of cold's geometry: the frame geometry comes from the cache);
* ``serial`` and ``workers2``: the camera-changed scene into fresh folders, warm cache, one
  process against ``--workers 2`` (one thread each; goal: at most 1.15x serial wall time);

and the cache's bytes per frame.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent


def run(name: str, scene: Path, out: Path, cache: Path, frames: str | None, *extra: str) -> dict:
    command = [
        sys.executable,
        "-m",
        "pipeline.cli",
        "render",
        str(scene),
        "--out",
        str(out),
        "--cache",
        str(cache),
        "--json",
        *extra,
    ] + (["--frames", frames] if frames else [])
    began = time.perf_counter()
    result = subprocess.run(
        command, capture_output=True, text=True, cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, check=False
    )
    wall = time.perf_counter() - began
    if result.returncode != 0:
        raise SystemExit(f"{name}: crackle render failed:\n{result.stderr}")
    report = json.loads(result.stdout.strip().splitlines()[-1])
    row = {
        "run": name,
        "wall_seconds": round(wall, 3),
        "frames": report["frames"],
        "seconds": report["seconds"],
        "cache": report["cache"],
    }
    print(json.dumps(row), flush=True)
    return row


def main(scene: Path, frames: str | None) -> None:
    root = REPO / "renders" / "bench" / "pipeline"
    shutil.rmtree(root, ignore_errors=True)
    cache = root / "cache"
    cold = run("cold", scene, root / "cold", cache, frames)
    rerun = run("rerun", scene, root / "cold", cache, frames)
    moved = root / f"{scene.stem}-camera.toml"
    text = scene.read_text()
    moved.write_text(text.replace("fov = 45.0", "fov = 40.0", 1).replace("\nname = ", "\n# camera changed\nname = ", 1))
    for asset in ("hdri",):
        if (scene.parent / asset).exists() and not (root / asset).exists():
            shutil.copytree(scene.parent / asset, root / asset)
    camera = run("camera", moved, root / "camera", cache, frames)
    serial = run("serial", moved, root / "serial", cache, frames)
    workers = run("workers2", moved, root / "workers2", cache, frames, "--workers", "2")
    identical = all((root / "serial" / p.name).read_bytes() == p.read_bytes() for p in (root / "workers2").glob("*.exr"))
    entries = [p for p in cache.rglob("*.entry")]
    frame_count = cold["frames"]["rendered"]
    by_stage: dict[str, int] = {}
    for path in entries:
        stage = path.parent.parent.name
        by_stage[stage] = by_stage.get(stage, 0) + path.stat().st_size
    summary = {
        "rerun_over_cold": round(rerun["wall_seconds"] / cold["wall_seconds"], 4),
        "camera_geometry_over_cold_geometry": round(camera["seconds"]["geometry"] / max(cold["seconds"]["geometry"], 1e-9), 4),
        "camera_geometry_misses": sum(v["misses"] for k, v in camera["cache"].items() if k != "render"),
        "workers2_over_serial": round(workers["wall_seconds"] / serial["wall_seconds"], 4),
        "workers2_bytes_equal_serial": identical,
        "cache_bytes_per_frame": round(sum(by_stage.values()) / max(frame_count, 1)),
        "cache_bytes_by_stage": by_stage,
    }
    print(json.dumps({"benchmark": "pipeline", "scene": scene.name, "frames": frame_count, "summary": summary}))


if __name__ == "__main__":
    arguments = sys.argv[1:]
    chosen_frames = None
    if "--frames" in arguments:
        k = arguments.index("--frames")
        chosen_frames = arguments[k + 1]
        del arguments[k : k + 2]
    main(Path(arguments[0]).resolve() if arguments else REPO / "scenes" / "icefield.toml", chosen_frames)
