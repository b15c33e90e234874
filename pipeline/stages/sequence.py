"""Rendering a scene's frames to an EXR sequence: scene -> geometry per frame -> Mitsuba -> EXR."""

from __future__ import annotations

import ctypes
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline import __version__
from pipeline.crack.atlas import Atlas
from pipeline.render.exr import write_exr
from pipeline.scene.model import Scene
from pipeline.stages.frames import frame_geometry, prepare


@dataclass(frozen=True)
class SequenceSummary:
    """What a render wrote, and how long it took (seconds)."""

    paths: tuple[Path, ...]
    variant: str
    prepare_seconds: float
    geometry_seconds: float
    render_seconds: float
    write_seconds: float
    total_seconds: float

    def line(self) -> str:
        frames = len(self.paths)
        per_frame = self.total_seconds / max(frames, 1)
        where = self.paths[0].parent if self.paths else "nowhere"
        names = f"{self.paths[0].name} .. {self.paths[-1].name}" if self.paths else "no frames"
        return (f"wrote {frames} frame(s) to {where}/ ({names}) with {self.variant}: {per_frame:.2f} s per frame "
                f"(render {self.render_seconds / max(frames, 1):.2f} s, geometry {self.geometry_seconds / max(frames, 1):.2f} s), "
                f"{self.total_seconds:.1f} s in all")


def release_free_memory() -> None:
    """Give freed heap memory back to the system (glibc's ``malloc_trim``; a no-op elsewhere).

    Each frame allocates and frees meshes, tubes and Boolean scratch of a different size; glibc
    keeps freed blocks in its arenas, so without this a long sequence's resident memory creeps up
    although nothing leaks.
    """
    global _LIBC
    if _LIBC is None:
        try:
            _LIBC = ctypes.CDLL("libc.so.6")
        except OSError:
            _LIBC = False
    if _LIBC:
        _LIBC.malloc_trim(0)


_LIBC: ctypes.CDLL | bool | None = None


class FrameWriter:
    """Writes EXRs on a background thread while the next frame is computed and rendered: OpenEXR
    compresses without holding the GIL, so the write overlaps with the render. :meth:`close`
    waits for every write and re-raises the first failure."""

    def __init__(self) -> None:
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="exr")
        self._pending: list[Future] = []

    def submit(self, path: Path, beauty: np.ndarray, layers: dict[str, np.ndarray], attributes: dict) -> None:
        self._pending.append(self._pool.submit(write_exr, path, beauty, layers, attributes))

    def close(self) -> list[Path]:
        try:
            return [future.result() for future in self._pending]
        finally:
            self._pool.shutdown(wait=True)


def output_path(scene: Scene, out_dir: Path, frame: int) -> Path:
    """``<out>/<scene>.<frame:04d>.exr``."""
    return Path(out_dir) / f"{scene.name}.{frame:04d}.exr"


def render_sequence(scene: Scene, frames: tuple[int, int], out_dir: Path, variant: str,
                    resolution: tuple[int, int] | None = None, spp: int | None = None, atlas: Atlas | None = None,
                    progress: Callable[[int, int, str], None] | None = None) -> SequenceSummary:
    """Render frames ``frames[0]..frames[1]`` (inclusive) of ``scene`` into ``out_dir``.

    Args:
        scene: the validated scene.
        frames: first and last frame.
        out_dir: where the EXRs go.
        variant: a working Mitsuba variant (see :func:`pipeline.render.mitsuba_backend.choose_variant`).
        resolution, spp: overrides of the scene's render settings.
        atlas: where templates come from.
        progress: called after each frame with (done, total, message).
    """
    from pipeline.render.mitsuba_backend import MitsubaRenderer

    started = time.perf_counter()
    prepared = prepare(scene, atlas)
    renderer = MitsubaRenderer(scene, variant, resolution, spp)
    prepare_seconds = time.perf_counter() - started
    numbers = list(range(frames[0], frames[1] + 1))
    writer = FrameWriter()
    geometry_seconds = render_seconds = write_seconds = 0.0
    for done, number in enumerate(numbers, start=1):
        t = scene.frame_time(number)
        began = time.perf_counter()
        objects = frame_geometry(prepared, t)
        geometry_seconds += time.perf_counter() - began
        seed = scene.frame_seed(number)
        frame = renderer.render(objects, t, seed)
        render_seconds += frame.render_seconds
        wrote = time.perf_counter()
        attributes = {
            "frame": number, "fps": float(scene.render.fps), "time": float(t), "software": f"crackle {__version__}",
            "seed": seed, "spp": int(renderer.spp), "variant": variant, "sceneHash": scene.digest,
            "scene": scene.name,
        }
        writer.submit(output_path(scene, out_dir, number), frame.beauty, frame.layers, attributes)
        release_free_memory()
        write_seconds += time.perf_counter() - wrote
        if progress:
            progress(done, len(numbers), f"frame {number} ({frame.render_seconds:.2f} s render)")
    paths = writer.close()
    return SequenceSummary(tuple(paths), variant, prepare_seconds, geometry_seconds, render_seconds, write_seconds,
                           time.perf_counter() - started)
