"""The README's gallery: one small picture per shipped scene (issue 13, part 4), and its numbers.

    bash .ci/gallery            # or: .venv/bin/python .ci/gallery.py [scene ...]

Renders each scene's showcase frame (its last frame: a grown crack) at 256 pixels wide and its
aspect, 16 spp, denoised, through the stage cache; writes gallery/<scene>.png (a 256-colour
palette keeps the folder a few hundred KiB) and prints one Markdown row per scene: figure, crack
nodes, triangles in and out, geometry and render seconds.
"""

from __future__ import annotations

import re
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from PIL import Image  # noqa: E402

from pipeline.crack.atlas import Atlas  # noqa: E402
from pipeline.preview import PreviewSettings, layer_picture  # noqa: E402
from pipeline.render.exr import read_exr  # noqa: E402
from pipeline.render.variants import choose_variant  # noqa: E402
from pipeline.scene.loader import load_scene  # noqa: E402
from pipeline.stages.cache import StageCache, default_cache_root  # noqa: E402
from pipeline.stages.graph import SceneGraph  # noqa: E402
from pipeline.stages.request import RenderRequest  # noqa: E402
from pipeline.stages.sequence import render_sequence  # noqa: E402

WIDTH = 256


def figure_of(path: Path) -> str:
    match = re.search(r"Fig(?:ure)?\.? ?(\d+)", path.read_text())
    return match.group(1) if match else "-"


def main(names: list[str]) -> None:
    atlas = Atlas.default()
    cache = StageCache(default_cache_root())
    variant = choose_variant("auto")
    scenes = [REPO / "scenes" / f"{name}.toml" for name in names] if names else sorted((REPO / "scenes").glob("*.toml"))
    out = REPO / "gallery"
    out.mkdir(exist_ok=True)
    print("| scene | figure | crack nodes | triangles in | triangles out | geometry s/frame | render s/frame |")
    print("|---|---|---|---|---|---|---|")
    for path in scenes:
        scene = load_scene(path, atlas)
        frame = scene.render.frames[1]
        width, height = scene.render.resolution
        resolution = (WIDTH, max(2, round(WIDTH * height / width)))
        graph = SceneGraph(scene, atlas, cache)
        began = time.perf_counter()
        graph.validate()
        prepare = time.perf_counter() - began
        with tempfile.TemporaryDirectory() as scratch:
            summary = render_sequence(
                scene,
                RenderRequest((frame, frame), Path(scratch), variant, resolution, 16, denoise=True, force=True),
                atlas,
                cache,
            )
            channels, _ = read_exr(summary.paths[0])
        picture = layer_picture(channels, PreviewSettings(), None, summary.paths[0])
        Image.fromarray(picture).quantize(256, dither=Image.Dither.FLOYDSTEINBERG).save(out / f"{scene.name}.png", optimize=True)
        nodes = [graph.template(crack).pattern.node_count for spec in scene.objects for crack in spec.cracks]
        cracked = [k for k, spec in enumerate(scene.objects) if spec.cracks]
        triangles_in = sum(len(graph.mesh(k).faces) for k in cracked)
        objects = graph.objects_at(frame)
        triangles_out = sum(len(objects[k].surface.faces) + len(objects[k].crack.faces) for k in cracked)
        print(
            f"| {scene.name} | {figure_of(path)} | {' + '.join(map(str, nodes))} | {triangles_in} | {triangles_out} "
            f"| {prepare + summary.geometry_seconds:.1f} | {summary.render_seconds:.1f} |",
            flush=True,
        )
    print(f"gallery: {len(scenes)} picture(s) in {out}/", file=sys.stderr)


if __name__ == "__main__":
    main(sys.argv[1:])
