"""Renderer backends for tests (``backend="fake_backend:FakeRenderer"``): importable by module
path, so Dask worker processes load them too (tests put this folder on ``PYTHONPATH``).

``FakeRenderer`` draws flat images of the objects' crack triangle counts. ``FailingRenderer``
fails the frames listed in ``$CRACKLE_TEST_FAIL`` (``"2,5"``) on their first
``$CRACKLE_TEST_FAIL_TIMES`` attempts (default: always), counting attempts in files under
``$CRACKLE_TEST_FAIL_DIR``, so a retry on another process sees the earlier attempts.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pipeline.render.backend import RenderedFrame


class FakeRenderer:
    def __init__(self, scene, layers, variant, resolution=None, spp=None) -> None:
        self.size = resolution or scene.render.resolution
        self.layers = layers
        self.scene = scene
        self.closed = False

    def settings(self) -> dict:
        return {"renderer": "fake 1.0", "variant": "none", "sampler": "none", "spp": 1, "integrator": "none", "maxDepth": 0}

    def render(self, objects, time, seed) -> RenderedFrame:
        width, height = self.size
        level = sum(len(o.crack.faces) for o in objects) / 1e4
        layers = {name: np.full((height, width, {"albedo": 3, "N": 3}.get(name, 1)), 0.5, np.float32) for name in self.layers}
        return RenderedFrame(np.full((height, width, 4), level, np.float32), layers, 0.0)

    def close(self) -> None:
        self.closed = True


class FailingRenderer(FakeRenderer):
    def render(self, objects, time, seed) -> RenderedFrame:
        frame = int(round(time * self.scene.render.fps))
        failing = {int(f) for f in os.environ.get("CRACKLE_TEST_FAIL", "").split(",") if f}
        if frame in failing:
            folder = Path(os.environ["CRACKLE_TEST_FAIL_DIR"])
            folder.mkdir(parents=True, exist_ok=True)
            attempts = folder / f"frame-{frame}"
            with attempts.open("a") as log:
                log.write(f"{os.getpid()}\n")
            times = int(os.environ.get("CRACKLE_TEST_FAIL_TIMES", "1000"))
            if len(attempts.read_text().splitlines()) <= times:
                raise RuntimeError(f"injected failure of frame {frame}")
        return super().render(objects, time, seed)


class RecordingRenderer(FakeRenderer):
    """Saves what it receives, per frame, to ``$CRACKLE_TEST_RECORD/<frame>.npz``: each object's
    surface and crack positions and faces, exactly as given (tests compare exports with them)."""

    def render(self, objects, time, seed) -> RenderedFrame:
        frame = int(round(time * self.scene.render.fps))
        arrays = {}
        for item in objects:
            for part in ("surface", "crack"):
                mesh = getattr(item, part)
                arrays[f"{item.name}.{part}.vertices"] = mesh.vertices
                arrays[f"{item.name}.{part}.faces"] = mesh.faces
        folder = Path(os.environ["CRACKLE_TEST_RECORD"])
        folder.mkdir(parents=True, exist_ok=True)
        np.savez(folder / f"{frame}.npz", **arrays)
        return super().render(objects, time, seed)
