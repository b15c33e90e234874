"""Rendering a scene's frames to an EXR sequence: scene -> geometry per frame -> renderer ->
denoiser -> EXR.

The loop knows the renderer only through :class:`pipeline.render.backend.Renderer`; EXR headers
record what was done: the renderer's own settings (variant, sampler, samples actually used,
integrator), the denoiser (or ``none``) and which layer holds which image.
"""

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
from pipeline.layers import DENOISER_GUIDES
from pipeline.render.backend import Renderer, open_renderer
from pipeline.render.denoise import denoise, denoiser_description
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
    denoise_seconds: float
    write_seconds: float
    total_seconds: float

    def line(self) -> str:
        frames = len(self.paths)
        per_frame = self.total_seconds / max(frames, 1)
        where = self.paths[0].parent if self.paths else "nowhere"
        names = f"{self.paths[0].name} .. {self.paths[-1].name}" if self.paths else "no frames"
        denoised = f", denoise {self.denoise_seconds / max(frames, 1):.2f} s" if self.denoise_seconds else ""
        return (f"wrote {frames} frame(s) to {where}/ ({names}) with {self.variant}: {per_frame:.2f} s per frame "
                f"(render {self.render_seconds / max(frames, 1):.2f} s, geometry {self.geometry_seconds / max(frames, 1):.2f} s"
                f"{denoised}), {self.total_seconds:.1f} s in all")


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

    def submit(self, path: Path, layers: dict[str, np.ndarray], attributes: dict) -> None:
        """Queue one frame's write; first wait for the frame before the previous one and raise its
        failure, so a full disk stops the sequence within a frame of where it happened (instead
        of rendering every frame and failing at the end) and at most two frames wait in memory."""
        if len(self._pending) >= 2:
            self._pending[-2].result()
        for future in self._pending:
            if future.done():
                future.result()  # raises a write's failure now
        self._pending.append(self._pool.submit(write_exr, path, layers, attributes))

    def close(self) -> list[Path]:
        try:
            return [future.result() for future in self._pending]
        finally:
            self._pool.shutdown(wait=True)


def output_path(scene: Scene, out_dir: Path, frame: int) -> Path:
    """``<out>/<scene>.<frame:04d>.exr``."""
    return Path(out_dir) / f"{scene.name}.{frame:04d}.exr"


def frame_layers(scene: Scene, denoised: bool) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The layers the renderer must produce, and those written to the EXR (besides the beauty)."""
    written = tuple(scene.render.aovs)
    produced = tuple(dict.fromkeys(written + (DENOISER_GUIDES if denoised else ())))
    return produced, written


def finish_frame(scene: Scene, renderer: Renderer, rendered, number: int, time_s: float, seed: int,
                 denoised: bool) -> tuple[dict[str, np.ndarray], dict[str, int | float | str], float]:
    """The layers and header of one rendered frame (denoising it when asked), and the denoise seconds."""
    _, written = frame_layers(scene, denoised)
    layers: dict[str, np.ndarray] = {name: rendered.layers[name] for name in written}
    seconds = 0.0
    if denoised:
        began = time.perf_counter()
        clean = denoise(rendered.beauty[..., :3], rendered.layers["albedo"], rendered.layers["N"], scene.render.denoise_quality)
        seconds = time.perf_counter() - began
        layers["beauty"] = np.concatenate([clean, rendered.beauty[..., 3:]], axis=-1)
        layers["noisy"] = rendered.beauty
    else:
        layers["beauty"] = rendered.beauty
    attributes: dict[str, int | float | str] = {
        "frame": number, "fps": float(scene.render.fps), "time": float(time_s), "software": f"crackle {__version__}",
        "seed": seed, "scene": scene.name, "sceneHash": scene.digest,
        "denoiser": denoiser_description(scene.render.denoise_quality) if denoised else "none",
        "layers": ("RGBA=denoised beauty; noisy.RGBA=raw render" if denoised else "RGBA=raw render")
                  + "".join(f"; {name}" for name in written),
    }
    attributes.update(renderer.settings())
    return layers, attributes, seconds


def render_sequence(scene: Scene, frames: tuple[int, int], out_dir: Path, variant: str,
                    resolution: tuple[int, int] | None = None, spp: int | None = None, atlas: Atlas | None = None,
                    progress: Callable[[int, int, str], None] | None = None, denoise_frames: bool | None = None,
                    backend: str = "mitsuba") -> SequenceSummary:
    """Render frames ``frames[0]..frames[1]`` (inclusive) of ``scene`` into ``out_dir``.

    Args:
        scene: the validated scene.
        frames: first and last frame.
        out_dir: where the EXRs go.
        variant: a working backend variant (see :func:`pipeline.render.mitsuba_backend.choose_variant`).
        resolution, spp: overrides of the scene's render settings.
        atlas: where templates come from.
        progress: called after each frame with (done, total, message).
        denoise_frames: override of the scene's ``render.denoise``.
        backend: the renderer backend (see :data:`pipeline.render.backend.BACKENDS`).
    """
    started = time.perf_counter()
    denoised = scene.render.denoise if denoise_frames is None else denoise_frames
    prepared = prepare(scene, atlas)
    produced, _ = frame_layers(scene, denoised)
    renderer = open_renderer(scene, produced, variant, resolution, spp, backend)
    prepare_seconds = time.perf_counter() - started
    numbers = list(range(frames[0], frames[1] + 1))
    writer = FrameWriter()
    geometry_seconds = render_seconds = denoise_seconds = write_seconds = 0.0
    try:
        for done, number in enumerate(numbers, start=1):
            t = scene.frame_time(number)
            began = time.perf_counter()
            objects = frame_geometry(prepared, t)
            geometry_seconds += time.perf_counter() - began
            seed = scene.frame_seed(number)
            rendered = renderer.render(objects, t, seed)
            render_seconds += rendered.seconds
            layers, attributes, seconds = finish_frame(scene, renderer, rendered, number, t, seed, denoised)
            denoise_seconds += seconds
            wrote = time.perf_counter()
            writer.submit(output_path(scene, out_dir, number), layers, attributes)
            release_free_memory()
            write_seconds += time.perf_counter() - wrote
            if progress:
                progress(done, len(numbers), f"frame {number} ({rendered.seconds:.2f} s render)")
    finally:
        paths = writer.close()
        renderer.close()
    return SequenceSummary(tuple(paths), variant, prepare_seconds, geometry_seconds, render_seconds, denoise_seconds,
                           write_seconds, time.perf_counter() - started)
