"""Look development sheet (issue 36): the glass and ice scenes from two views, one labelled contact sheet.

    .venv/bin/python tests/bench/bench_look.py OUT.png [--atlas DIR] [--label TEXT] [--spp N]
        [--resolution 640x360] [--impact] [scene.toml ...]

Each scene's last frame (its crack complete, or as grown then) is rendered at the resolution
(640x360 by default) with the scene's own samples, denoiser and seed, from the scene's camera and
from it orbited 40 degrees about the vertical through its target. Rows: scenes; columns: the two
views. Prints one JSON line per picture (seconds of geometry and render, the crack mask's share of
the pixels) and writes the sheet. ``--atlas`` renders with another atlas: a worktree's
``atlas/`` gives the look before a change to the templates, the same code otherwise.
``--impact`` replaces the orbited view by a close-up of the first crack's impact node (its
root), 0.6 of the crack's scale across, seen from the camera's side: where the crushed zone and
its crater are (this file needs nothing newer than the root node, so a copy of it renders the
same close-up in a worktree of older code). ``--along`` looks instead at the binary node nearest
to 0.5 pattern units from the root, 0.3 of the crack's scale across: where a section leans.

Default scenes: the shipped vase, wine glass, pan glass and ice field, and docs/lookdev/scenes/
(a glass knot, an ice block: meshes no shipped scene uses).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
sys.path.insert(0, str(REPO))

SCENES = [
    REPO / "scenes" / "vase.toml",
    REPO / "scenes" / "wineglass.toml",
    REPO / "scenes" / "panglass.toml",
    REPO / "scenes" / "icefield.toml",
    REPO / "docs" / "lookdev" / "scenes" / "glass_knot.toml",
    REPO / "docs" / "lookdev" / "scenes" / "ice_eight.toml",
]
#: Degrees the second view is orbited about the vertical through the camera's target.
ORBIT = 40.0


def orbited(key, degrees: float):
    """A camera key turned ``degrees`` about the vertical (z) through its target."""
    angle = math.radians(degrees)
    target = np.array(key.target)
    offset = np.array(key.origin) - target
    turn = np.array([[math.cos(angle), -math.sin(angle), 0.0], [math.sin(angle), math.cos(angle), 0.0], [0.0, 0.0, 1.0]])
    return dataclasses.replace(key, origin=tuple(float(c) for c in target + turn @ offset))


#: Width of the ``--impact`` close-up, as a share of the crack's scale (world units).
IMPACT_VIEW = 0.6


#: Graph distance from the root (pattern units) of the node ``--along`` looks at, and the view's width.
ALONG_DISTANCE, ALONG_VIEW = 0.5, 0.3


def along_node(pattern) -> int:
    """The binary node nearest to :data:`ALONG_DISTANCE` from the root: the pattern's, so the same
    node before and after a change to the sections."""
    distance = pattern.distances_from(0)
    score = np.where((pattern.degrees == 2) & np.isfinite(distance), np.abs(distance - ALONG_DISTANCE), np.inf)
    return int(np.argmin(score))


def impact_view(scene, atlas, key, along: bool = False):
    """A camera key looking at the first crack's root node (``along``: a node half way out,
    :func:`along_node`) from the side ``key`` sees it from, ``IMPACT_VIEW`` (``ALONG_VIEW``) of
    the crack's scale across (None for a scene without cracks)."""
    from pipeline.geometry.object_frame import apply_transform
    from pipeline.stages.frames import prepare

    for spec, item in zip(scene.objects, prepare(scene, atlas)):
        if item.cracks:
            crack = item.cracks[0]
            node = along_node(crack.timing.template.pattern) if along else 0
            centre = apply_transform(item.to_world, crack.skeleton.nodes[node][None])[0]
            across = (ALONG_VIEW if along else IMPACT_VIEW) * crack.scale * spec.scale
            distance = 0.5 * across / math.tan(math.radians(0.5 * scene.camera.fov))
            back = np.array(key.origin) - centre
            origin = centre + back / np.linalg.norm(back) * distance
            return dataclasses.replace(key, origin=tuple(map(float, origin)), target=tuple(map(float, centre)))
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("scenes", nargs="*", type=Path)
    parser.add_argument("--atlas", type=Path, default=REPO / "atlas")
    parser.add_argument("--label", default="")
    parser.add_argument("--spp", type=int, default=None)
    parser.add_argument("--resolution", default="640x360")
    parser.add_argument("--impact", action="store_true", help="a close-up of the impact node instead of the orbit")
    parser.add_argument("--along", action="store_true", help="a close-up of a node half way out instead of the orbit")
    arguments = parser.parse_args()

    from pipeline.crack.atlas import Atlas
    from pipeline.preview import contact_sheet, view_rgb, write_png
    from pipeline.render.exr import read_exr
    from pipeline.render.variants import choose_variant
    from pipeline.scene.loader import load_scene
    from pipeline.stages.cache import StageCache
    from pipeline.stages.request import RenderRequest
    from pipeline.stages.sequence import render_sequence

    width, height = (int(v) for v in arguments.resolution.split("x"))
    atlas = Atlas(arguments.atlas)
    variant = choose_variant("auto")
    pictures, labels = [], []
    with tempfile.TemporaryDirectory() as folder:
        cache = StageCache(Path(folder) / "cache")
        for path in arguments.scenes or SCENES:
            scene = load_scene(path, atlas)
            last = scene.render.frames[1]
            key = scene.camera.at(scene.frame_time(last))
            if arguments.impact or arguments.along:
                second = ("along" if arguments.along else "impact", impact_view(scene, atlas, key, arguments.along))
            else:
                second = (f"orbit {ORBIT:.0f}", orbited(key, ORBIT))
            for view, camera_key in (("camera", key), second):
                camera = dataclasses.replace(scene.camera, keys=(dataclasses.replace(camera_key, time=0.0),))
                posed = dataclasses.replace(scene, camera=camera)
                out = Path(folder) / f"{scene.name}_{len(pictures)}"
                began = time.perf_counter()
                summary = render_sequence(
                    posed, RenderRequest((last, last), out, variant, resolution=(width, height), spp=arguments.spp), atlas, cache
                )
                seconds = time.perf_counter() - began
                channels, _ = read_exr(summary.paths[0])
                rgb = np.stack([channels[c] for c in "RGB"], axis=-1)
                crack = float((channels["crack.Y"] > 0.5).mean()) if "crack.Y" in channels else None
                print(
                    json.dumps(
                        {
                            "scene": scene.name,
                            "view": view,
                            "frame": last,
                            "seconds": round(seconds, 2),
                            "geometry_seconds": round(summary.prepare_seconds + summary.geometry_seconds, 2),
                            "render_seconds": round(summary.render_seconds + summary.denoise_seconds, 2),
                            "crack_share": crack,
                            "atlas": str(arguments.atlas),
                        }
                    ),
                    flush=True,
                )
                pictures.append(view_rgb(rgb))
                labels.append(f"{arguments.label} {scene.name} frame {last}, {view}".strip())
    write_png(arguments.out, contact_sheet(pictures, labels, columns=2))
    print(f"wrote {arguments.out} ({len(pictures)} pictures)")


if __name__ == "__main__":
    main()
