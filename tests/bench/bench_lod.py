"""Benchmark of cracks as maps (issue 39). Prints one JSON object per benchmark, one per line.

    .venv/bin/python tests/bench/bench_lod.py [distances] [sequence] [--quick]

``distances``: the courtyard's near wall and its two stone cracks seen head on from 2 to 32 m
(camera moved back along the wall's normal, 480 px wide, 40 degrees), each distance rendered
with the cracks carved and drawn as maps, the same samples (64 spp, no denoiser, one seed).
Per distance: the widest section's width in pixels; LDR-FLIP of the maps frame against the
geometry frame over the whole frame and over the cracks' box (their pixels and 4 around); the
triangles handed to the renderer and the geometry seconds of one frame (a carve, or a bake) of
each, and the render seconds of each.

``sequence``: the courtyard scene's 48 frames rendered twice from a cold stage cache, with its
cracks on ``auto`` and all carved (``lod = "geometry"``), at its own settings (``--quick``: 240x135,
4 spp): seconds in all, of geometry and of rendering, and the triangles of its last frame.

``heavy``: the statue (the bunny, 70k triangles) with its crack carved and as maps, one frame:
geometry seconds (the atlas by xatlas, once per mesh and then from the stage cache; the first
frame; a frame whose crack changed), triangles, render seconds, FLIP.
Measured in one run; not a unit test (timings on a shared machine are noisy).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from pipeline.check.diff import flip_map  # noqa: E402
from pipeline.crack.atlas import Atlas  # noqa: E402
from pipeline.render.mitsuba_backend import MitsubaRenderer  # noqa: E402
from pipeline.render.variants import choose_variant  # noqa: E402
from pipeline.scene.loader import load_scene  # noqa: E402
from pipeline.scene.model import CameraKey  # noqa: E402
from pipeline.stages.cache import StageCache  # noqa: E402
from pipeline.stages.frames import object_at  # noqa: E402
from pipeline.stages.graph import SceneGraph  # noqa: E402
from pipeline.stages.lod import crack_extent, pixels_wide  # noqa: E402
from pipeline.stages.request import RenderRequest  # noqa: E402
from pipeline.stages.sequence import render_sequence  # noqa: E402

SCENE = REPO / "scenes" / "courtyard.toml"
DISTANCES = (2.0, 4.0, 8.0, 16.0, 32.0)


def _with_lod(scene, lod: str):
    objects = tuple(
        dataclasses.replace(spec, cracks=tuple(dataclasses.replace(crack, lod=lod) for crack in spec.cracks))
        for spec in scene.objects
    )
    return dataclasses.replace(scene, objects=objects)


def _wall_only(scene, distance: float):
    """The ground and the near wall, the camera ``distance`` in front of the wall's cracks."""
    ground, wall = scene.objects[0], scene.objects[1]
    key = CameraKey(0.0, (-0.15, 1.2 - 0.2 - distance, 0.95), (-0.15, 1.2, 0.95), (0.0, 0.0, 1.0))
    render = dataclasses.replace(scene.render, frames=(0, 0), denoise=False, aovs=("crack",))
    return dataclasses.replace(
        scene, objects=(ground, wall), camera=dataclasses.replace(scene.camera, keys=(key,)), render=render
    )


def distances(variant: str, spp: int) -> dict:
    atlas = Atlas.default()
    base = load_scene(SCENE, atlas)
    rows = []
    for distance in DISTANCES:
        row: dict = {"distance_m": distance}
        frames = {}
        for lod in ("geometry", "maps"):
            scene = _with_lod(_wall_only(base, distance), lod)
            graph = SceneGraph(scene, atlas, StageCache(None))
            prepared = graph.prepared(1)
            lods, resolution = graph.drawn(1, 0.0)
            if lod == "maps":
                object_at(prepared, 0.0, lods, resolution)  # the atlas and texels: once per sequence
                prepared.last.pop("posed", None)
                prepared.last.pop("identity", None)
            began = time.perf_counter()
            wall = object_at(prepared, 0.0, lods, resolution)
            row[f"{lod}_geometry_s"] = round(time.perf_counter() - began, 4)
            row[f"{lod}_triangles"] = int(len(wall.surface.faces) + len(wall.crack.faces))
            if lod == "maps":
                row["maps_resolution"] = resolution
                row["widest_px"] = round(
                    max(pixels_wide(scene, 0.0, crack_extent(c.chains, scene.objects[1].to_world())) for c in prepared.cracks), 3
                )
            objects = [graph.object_at(0, 0), wall]
            renderer = MitsubaRenderer(scene, ("crack",), variant, spp=spp)
            try:
                renderer.render(objects, 0.0, 5)  # compile
                began = time.perf_counter()
                frame = renderer.render(objects, 0.0, 5)
                row[f"{lod}_render_s"] = round(time.perf_counter() - began, 4)
            finally:
                renderer.close()
            frames[lod] = frame
        geometry, maps = frames["geometry"], frames["maps"]
        whole, _ = flip_map(geometry.beauty[..., :3], maps.beauty[..., :3])
        crack = (geometry.layers["crack"][..., 0] > 0.05) | (maps.layers["crack"][..., 0] > 0.05)
        rows_, columns = np.nonzero(crack)
        if len(rows_):
            top, bottom = max(rows_.min() - 4, 0), rows_.max() + 5
            left, right = max(columns.min() - 4, 0), columns.max() + 5
            box, _ = flip_map(geometry.beauty[top:bottom, left:right, :3], maps.beauty[top:bottom, left:right, :3])
            row["flip_crack_box"] = round(float(box), 4)
            row["crack_box_px"] = [int(bottom - top), int(right - left)]
        row["flip_frame"] = round(float(whole), 4)
        rows.append(row)
        print(json.dumps(row), file=sys.stderr)
    return {"benchmark": "distances", "scene": "courtyard (near wall)", "spp": spp, "rows": rows}


def sequence(variant: str, quick: bool) -> dict:
    atlas = Atlas.default()
    base = load_scene(SCENE, atlas)
    out: dict = {"benchmark": "sequence", "scene": "courtyard", "frames": list(base.render.frames)}
    resolution, spp = ((240, 135), 4) if quick else (None, None)
    for name, scene in (("auto", base), ("geometry", _with_lod(base, "geometry"))):
        with tempfile.TemporaryDirectory() as folder:
            request = RenderRequest(base.render.frames, Path(folder) / "out", variant, resolution, spp)
            began = time.perf_counter()
            summary = render_sequence(scene, request, atlas, StageCache(Path(folder) / "cache"))
            seconds = time.perf_counter() - began
            triangles = sum(
                len(o.surface.faces) + len(o.crack.faces) for o in SceneGraph(scene, atlas, StageCache(None)).objects_at(47)
            )
        out[name] = {
            "seconds": round(seconds, 2),
            "geometry_s": round(summary.geometry_seconds, 2),
            "render_s": round(summary.render_seconds, 2),
            "denoise_s": round(summary.denoise_seconds, 2),
            "triangles_last_frame": triangles,
        }
        print(json.dumps({name: out[name]}), file=sys.stderr)
    out["auto_over_geometry"] = round(out["auto"]["seconds"] / out["geometry"]["seconds"], 3)
    return out


def heavy(variant: str, spp: int) -> dict:
    """The statue (the bunny, 70k triangles, its crack through a carrier) at its camera, one frame,
    its crack carved and drawn as maps: geometry seconds cold (the maps' include the atlas) and
    warm (a frame whose crack changed: a carve against a bake), triangles, render seconds, and
    LDR-FLIP of the maps frame against the geometry frame over the crack's box."""
    atlas = Atlas.default()
    base = load_scene(REPO / "scenes" / "statue.toml", atlas)
    out: dict = {"benchmark": "heavy", "scene": "statue", "spp": spp}
    frames = {}
    for lod in ("geometry", "maps"):
        scene = _with_lod(base, lod)
        scene = dataclasses.replace(scene, render=dataclasses.replace(scene.render, denoise=False, aovs=("crack",)))
        graph = SceneGraph(scene, atlas, StageCache(None))
        index = next(k for k, spec in enumerate(scene.objects) if spec.cracks)
        prepared = graph.prepared(index)
        atlas_seconds = None
        if lod == "maps":
            began = time.perf_counter()
            prepared.last["atlas"] = graph.surface_atlas(index)  # xatlas, once per mesh (then from the stage cache)
            atlas_seconds = time.perf_counter() - began
        lods, resolution = graph.drawn(index, 0.0)
        began = time.perf_counter()
        item = object_at(prepared, 0.0, lods, resolution)
        cold = time.perf_counter() - began
        prepared.last.pop("posed", None)
        prepared.last.pop("identity", None)
        began = time.perf_counter()
        item = object_at(prepared, 0.0, lods, resolution)
        warm = time.perf_counter() - began
        objects = [graph.object_at(k, 0) if k != index else item for k in range(len(scene.objects))]
        renderer = MitsubaRenderer(scene, ("crack",), variant, spp=spp)
        try:
            renderer.render(objects, 0.0, 5)
            began = time.perf_counter()
            frames[lod] = renderer.render(objects, 0.0, 5)
            render = time.perf_counter() - began
        finally:
            renderer.close()
        out[lod] = {
            "geometry_cold_s": round(cold, 3),
            "geometry_s": round(warm, 3),
            "triangles": int(len(item.surface.faces) + len(item.crack.faces)),
            "render_s": round(render, 3),
            **({"maps_resolution": resolution, "atlas_s": round(atlas_seconds, 3)} if lod == "maps" else {}),
        }
        print(json.dumps({lod: out[lod]}), file=sys.stderr)
    geometry, maps = frames["geometry"], frames["maps"]
    crack = (geometry.layers["crack"][..., 0] > 0.05) | (maps.layers["crack"][..., 0] > 0.05)
    rows_, columns = np.nonzero(crack)
    top, bottom, left, right = max(rows_.min() - 4, 0), rows_.max() + 5, max(columns.min() - 4, 0), columns.max() + 5
    box, _ = flip_map(geometry.beauty[top:bottom, left:right, :3], maps.beauty[top:bottom, left:right, :3])
    out["flip_crack_box"] = round(float(box), 4)
    out["geometry_s_maps_over_carve"] = round(out["maps"]["geometry_s"] / out["geometry"]["geometry_s"], 3)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("benchmarks", nargs="*", default=["distances", "sequence", "heavy"])
    parser.add_argument("--quick", action="store_true", help="fewer samples: a smoke run")
    arguments = parser.parse_args()
    variant = choose_variant("auto")
    for name in arguments.benchmarks:
        if name == "distances":
            print(json.dumps(distances(variant, 16 if arguments.quick else 64)))
        elif name == "sequence":
            print(json.dumps(sequence(variant, arguments.quick)))
        elif name == "heavy":
            print(json.dumps(heavy(variant, 16 if arguments.quick else 64)))
        else:
            raise SystemExit(f"unknown benchmark {name!r}: distances, sequence or heavy")


if __name__ == "__main__":
    main()
