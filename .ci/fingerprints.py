"""SHA-256 fingerprints of what crackle makes, to prove a refactoring changed nothing: every
shipped scene's render keys and its frame geometry at its first and last frame, and nine carves
(three meshes x three templates, one through the carrier). Prints one line per item; diff two runs.

    .venv/bin/python .ci/fingerprints.py > before.txt   # ... change ...
    .venv/bin/python .ci/fingerprints.py > after.txt && diff before.txt after.txt

The pan glass (a 6,670-node star, 30 s to carve) is keyed but not carved.
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from pipeline.crack.atlas import Atlas  # noqa: E402
from pipeline.scene.loader import load_scene  # noqa: E402
from pipeline.scene.model import CrackSpec  # noqa: E402
from pipeline.stages.cache import StageCache  # noqa: E402
from pipeline.stages.cracking import crack_object  # noqa: E402
from pipeline.stages.graph import SceneGraph  # noqa: E402
from pipeline.stages.request import RenderRequest  # noqa: E402
from pipeline.stages.sequence import render_key_settings  # noqa: E402

CARVES = [
    ("tests/data/cube.off", "stone/branching", (0.0, 0.0, 1.0), None, False),
    ("tests/data/cube.off", "glass/star", (0.3, 0.2, 1.0), None, False),
    ("tests/data/cube.off", "wood/split", (1.0, 0.1, 0.2), None, False),
    ("tests/data/bunny00.off", "stone/branching", None, (0.0, 0.0, 5.0, 0.0, 0.0, -1.0), False),
    ("tests/data/bunny00.off", "ice/impact", None, (0.0, 0.0, 5.0, 0.0, 0.0, -1.0), False),
    ("tests/data/bunny00.off", "stone/branching", None, (0.0, 0.0, 5.0, 0.0, 0.0, -1.0), True),
    ("tests/data/camel.off", "glass/star", None, (0.0, -1.0, 0.3, 0.0, 1.0, 0.0), False),
    ("tests/data/camel.off", "metal/fatigue", None, (0.0, -1.0, 0.3, 0.0, 1.0, 0.0), False),
    ("tests/data/camel.off", "clay/network", None, (0.0, -1.0, 0.3, 0.0, 1.0, 0.0), False),
]


def digest(*arrays: np.ndarray) -> str:
    sha = hashlib.sha256()
    for array in arrays:
        sha.update(np.ascontiguousarray(array).tobytes())
    return sha.hexdigest()[:16]


def main() -> None:
    atlas = Atlas(REPO / "atlas")
    for path in sorted((REPO / "scenes").glob("*.toml")):
        scene = load_scene(path, atlas)
        graph = SceneGraph(scene, atlas, StageCache(None))
        first, last = scene.render.frames
        for frame in sorted({first, last}):
            settings = render_key_settings("llvm_ad_rgb", None, None, scene.render.denoise)
            print(f"{path.name} frame {frame} render key {graph.render_key(frame, settings)[:16]}", flush=True)
            if path.name == "panglass.toml":
                continue
            for item in graph.objects_at(frame):
                print(
                    f"{path.name} frame {frame} {item.name} surface {digest(item.surface.vertices, item.surface.faces)}"
                    f" crack {digest(item.crack.vertices, item.crack.faces)}",
                    flush=True,
                )
    for mesh, template, at, ray, carrier in CARVES:
        spec = CrackSpec(template, None, at, ray, (1.0, 0.0, 0.0) if at != (1.0, 0.1, 0.2) else (0.0, 0.0, 1.0), carrier=carrier)
        result = crack_object(REPO / mesh, spec, atlas)
        print(
            f"carve {mesh} {template} carrier={carrier}: {digest(result.cracked.vertices, result.cracked.faces)} "
            f"volume {digest(result.volume.vertices, result.volume.faces)}",
            flush=True,
        )
    # A frame, rendered: its pixels' SHA-256 as the EXR header records it.
    import tempfile

    from pipeline.render.exr import read_exr
    from pipeline.stages.sequence import render_sequence

    scene = load_scene(REPO / "tests" / "data" / "scenes" / "tiny_ice.toml", atlas)
    with tempfile.TemporaryDirectory() as folder:
        summary = render_sequence(scene, RenderRequest((3, 3), Path(folder), "llvm_ad_rgb"), atlas)
        _, header = read_exr(summary.paths[0])
        print(f"render tiny_ice frame 3: pixels {header['pixelsSha256'][:16]} key {header['renderKey'][:16]}")


if __name__ == "__main__":
    main()
