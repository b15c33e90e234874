"""Benchmarks of ``crackle export`` (issue 37, part 1). Prints one JSON object per benchmark.

    .venv/bin/python tests/bench/bench_export.py [sizes] [blender] [--scene scenes/icefield.toml]
        [--frame 12] [--resolution 320x180] [--samples 64] [--out DIR]

``sizes``: every shipped scene exported to ``.usdc`` with an empty stage cache (it carves) and
again (from the cache), seconds of each and the files' bytes; and the same frames' validation.

``blender``: the scene's stage imported into Blender 5.0.1 (``bpy`` in its own venv, named by
``$CRACKLE_BPY_PYTHON``, never a crackle dependency): what Blender sees (objects, frame range,
faces per frame of each mesh, materials), and a Cycles render of ``--frame`` beside crackle's own
render of it, both written as tone-mapped PNGs into ``--out`` (Blender's own view transform for
its render, crackle's ``preview --view aces2`` for crackle's).

Not unit tests: timings on a shared machine are noisy.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CRACKLE = [sys.executable, "-m", "pipeline.cli"]

BLENDER_SCRIPT = r"""
import json, sys, time
import bpy
stage, frame, resolution, samples, png, dielectrics = sys.argv[-6:]
dielectrics = json.loads(dielectrics)
frame, samples = int(frame), int(samples)
width, height = (int(v) for v in resolution.split("x"))
bpy.ops.wm.read_factory_settings(use_empty=True)
# Blender turns a DomeLight into the scene's world only where the scene has one (as a new file does).
bpy.context.scene.world = bpy.data.worlds.new("World")
began = time.perf_counter()
result = bpy.ops.wm.usd_import(filepath=stage)
seconds = time.perf_counter() - began
scene = bpy.context.scene
meshes = [thing for thing in scene.objects if thing.type == "MESH"]
report = {
    "import": sorted(result),
    "import_seconds": round(seconds, 2),
    "world": [node.type for node in scene.world.node_tree.nodes] if scene.world and scene.world.node_tree else None,
    "lights": sorted(f"{thing.name} ({thing.data.type})" for thing in scene.objects if thing.type == "LIGHT"),
    "objects": sorted(f"{thing.name} ({thing.type})" for thing in scene.objects),
    "frames": [scene.frame_start, scene.frame_end],
    "fps": scene.render.fps / scene.render.fps_base,
    "principled": {
        material.name: {
            name: (lambda value: round(value, 3) if isinstance(value, float) else [round(v, 3) for v in value])(
                material.node_tree.nodes["Principled BSDF"].inputs[name].default_value
            )
            for name in ("Alpha", "Transmission Weight", "IOR", "Roughness")
        }
        for material in bpy.data.materials
        if material.node_tree and "Principled BSDF" in material.node_tree.nodes
    },
    "materials": {thing.name: [slot.material.name for slot in thing.material_slots if slot.material] for thing in meshes},
    "modifiers": {thing.name: [modifier.type for modifier in thing.modifiers] for thing in meshes},
    "faces": {thing.name: [] for thing in meshes},
    "faces_by_material": {thing.name: {} for thing in meshes},
}
for number in range(scene.frame_start, scene.frame_end + 1):
    scene.frame_set(number)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    for thing in meshes:
        evaluated = thing.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        report["faces"][thing.name].append(len(mesh.polygons))
        counts = {}
        for polygon in mesh.polygons:
            counts[polygon.material_index] = counts.get(polygon.material_index, 0) + 1
        report["faces_by_material"][thing.name][number] = counts
        evaluated.to_mesh_clear()
cameras = [thing for thing in scene.objects if thing.type == "CAMERA"]
if cameras and png != "-":
    scene.camera = cameras[0]
    scene.frame_set(frame)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = True
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.filepath = png
    began = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    report["cycles_seconds"] = round(time.perf_counter() - began, 2)
    # Blender reads UsdPreviewSurface's opacity as alpha: clear glass and ice arrive invisible.
    # What a studio's one-line fix-up gives: the stage's dielectrics as transmission instead.
    for material in bpy.data.materials:
        if material.name in dielectrics and material.node_tree and "Principled BSDF" in material.node_tree.nodes:
            inputs = material.node_tree.nodes["Principled BSDF"].inputs
            inputs["Alpha"].default_value = 1.0
            inputs["Transmission Weight"].default_value = 1.0
    scene.render.filepath = png.replace(".png", "_transmission.png")
    bpy.ops.render.render(write_still=True)
    report["view_transform"] = scene.view_settings.view_transform
    report["camera"] = {"lens_mm": cameras[0].data.lens, "sensor_mm": cameras[0].data.sensor_width}
print("BLENDER " + json.dumps(report))
"""


def crackle(*arguments: str, cache: Path | None = None) -> tuple[float, str]:
    began = time.perf_counter()
    cached = ["--cache", str(cache)] if cache is not None else []
    run = subprocess.run([*CRACKLE, *arguments, *cached], cwd=REPO, capture_output=True, text=True, env=dict(os.environ))
    if run.returncode:
        raise SystemExit(f"crackle {' '.join(arguments)} failed: {run.stderr[-2000:]}")
    return time.perf_counter() - began, run.stdout


def bench_sizes(out: Path) -> dict:
    """Every shipped scene: export seconds without and with the stage cache, bytes written."""
    from pipeline.export.usd import validation_errors

    rows = []
    for scene in sorted((REPO / "scenes").glob("*.toml")):
        with tempfile.TemporaryDirectory() as folder:
            cache = Path(folder) / "cache"
            stage = out / f"{scene.stem}.usdc"
            cold, _ = crackle("export", str(scene), "-o", str(stage), "-q", "--json", cache=cache)
            warm, line = crackle("export", str(scene), "-o", str(stage), "-q", "--json", cache=cache)
            report = json.loads(line.strip().splitlines()[-1])
            rows.append(
                {
                    "scene": scene.stem,
                    "frames": report["frames"],
                    "cold_s": round(cold, 2),
                    "warm_s": round(warm, 2),
                    "export_s_in_process": report["seconds"],
                    "stage_bytes": stage.stat().st_size,
                    "all_bytes": report["bytes"],
                    "files": report["files"],
                    "triangles_last_frame": {name: counts[-1] for name, counts in report["triangles"].items()},
                    "validation_errors": len(validation_errors(stage)),
                }
            )
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    return {"benchmark": "sizes", "note": "cold: empty stage cache (carves); warm: the same export again", "rows": rows}


def bench_blender(scene: Path, frame: int, resolution: str, samples: int, out: Path) -> dict:
    """The stage in Blender: what it sees per frame, and Cycles beside crackle at ``frame``."""
    python = os.environ.get("CRACKLE_BPY_PYTHON")
    if not python or not Path(python).exists():
        return {"benchmark": "blender", "blender": "absent: set CRACKLE_BPY_PYTHON to a Python with bpy==5.0.1 (its own venv)"}
    cache = out / "cache"
    stage = out / f"{scene.stem}.usdc"
    export_s, _ = crackle("export", str(scene), "-o", str(stage), "-q", cache=cache)
    script = out / "blender_import.py"
    script.write_text(BLENDER_SCRIPT)
    cycles_png = out / f"{scene.stem}_{frame:04d}_cycles.png"
    from pxr import Usd

    opened = Usd.Stage.Open(str(stage))
    looks = opened.GetPrimAtPath("/World/Looks").GetChildren()
    dielectrics = [look.GetName() for look in looks if look.GetAttribute("crackle:family").Get() == "dielectric"]
    run = subprocess.run(
        [python, str(script), str(stage), str(frame), resolution, str(samples), str(cycles_png), json.dumps(dielectrics)],
        capture_output=True,
        text=True,
        timeout=3600,
    )
    line = next((text for text in run.stdout.splitlines() if text.startswith("BLENDER ")), None)
    if line is None:
        return {"benchmark": "blender", "failed": run.stderr[-3000:] + run.stdout[-3000:]}
    seen = json.loads(line[len("BLENDER ") :])
    # crackle's own frame, at the same size, shown through the same kind of view (ACES 2.0 SDR).
    frames = out / "crackle"
    render_s, _ = crackle(
        "render", str(scene), "--frames", f"{frame}-{frame}", "--resolution", resolution, "--out", str(frames), "-q", cache=cache
    )
    exr = sorted(frames.glob(f"*.{frame:04d}.exr"))[0]
    crackle_png = out / f"{scene.stem}_{frame:04d}_crackle.png"
    crackle("preview", str(exr), "-o", str(crackle_png), "--view", "aces2")
    return {
        "benchmark": "blender",
        "scene": scene.stem,
        "export_s": round(export_s, 2),
        "crackle_render_s": round(render_s, 2),
        "blender": seen,
        "pictures": [str(cycles_png), str(cycles_png).replace(".png", "_transmission.png"), str(crackle_png)],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("benchmarks", nargs="*", default=["sizes", "blender"])
    parser.add_argument("--scene", default=str(REPO / "scenes" / "icefield.toml"))
    parser.add_argument("--frame", type=int, default=12)
    parser.add_argument("--resolution", default="320x180")
    parser.add_argument("--samples", type=int, default=64)
    parser.add_argument("--out", default=str(REPO / "renders" / "bench_export"))
    arguments = parser.parse_args()
    out = Path(arguments.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in arguments.benchmarks:
        if name == "sizes":
            print(json.dumps(bench_sizes(out)))
        elif name == "blender":
            print(json.dumps(bench_blender(Path(arguments.scene), arguments.frame, arguments.resolution, arguments.samples, out)))
        else:
            raise SystemExit(f"unknown benchmark {name!r}: sizes or blender")


if __name__ == "__main__":
    main()
