"""Rendering a scene's frames to an EXR sequence: scene -> geometry per frame -> renderer ->
denoiser -> EXR.

The loop knows the renderer only through :class:`pipeline.render.backend.Renderer`; EXR headers
record what was done: the renderer's own settings (variant, sampler, samples actually used,
integrator), the denoiser (or ``none``) and which layer holds which image.
"""

from __future__ import annotations

import ctypes
import json
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline import __version__
from pipeline.atomic import OutputError, remove_stale_temporaries
from pipeline.crack.atlas import Atlas
from pipeline.geometry.object_frame import ObjectFrame
from pipeline.layers import DENOISER_GUIDES, RANKED, VARIANCE_OF
from pipeline.render.backend import RenderedFrame, Renderer, RenderError, film_memory_problem, open_renderer
from pipeline.render.color import COLOR_SPACES, RENDERED, conversion_matrix, converted
from pipeline.render.cryptomatte import frame_mattes, named_pieces
from pipeline.render.denoise import denoise, denoiser_description
from pipeline.render.exr import verified_frame, write_exr
from pipeline.scene.model import Scene, SceneError
from pipeline.stages.cache import StageCache
from pipeline.stages.cracking import REMOVED_NOTICE_FRACTION
from pipeline.stages.graph import SceneGraph
from pipeline.stages.request import RenderRequest


@dataclass(frozen=True)
class SequenceSummary:
    """What a render wrote, skipped and could not render, and how long it took (seconds).

    Attributes:
        paths: every frame of the range that is on disk and up to date (rendered or skipped).
        rendered, skipped: frame numbers rendered now, and those already up to date.
        failed: ``(frame, message)`` of frames that could not be rendered (``keep_going``).
        cache: hits, misses and seconds per stage (:meth:`CacheStats.as_dict`).
        notices: what a user should hear (a crack that removes much of its object).
        build_seconds: the renderer building its scene on the first frame rendered (per process).
        update_seconds: handing the later frames' meshes and camera to it.
        jit_seconds: compiling (or loading from the kernel cache) the render's kernels, a part of
            ``render_seconds``.
        kernels: ``launched``, ``compiled``, ``from_disk`` (kernel counts, see
            :class:`pipeline.render.backend.KernelStats`) and ``compiled_at`` (the frames that
            compiled a render kernel from scratch: the costly ones; a scene update's small kernels
            count in ``compiled`` only).
    """

    paths: tuple[Path, ...]
    variant: str
    prepare_seconds: float
    geometry_seconds: float
    render_seconds: float
    denoise_seconds: float
    write_seconds: float
    total_seconds: float
    rendered: tuple[int, ...] = ()
    skipped: tuple[int, ...] = ()
    failed: tuple[tuple[int, str], ...] = ()
    cache: dict = field(default_factory=dict)
    out_dir: Path | None = None
    notices: tuple[str, ...] = ()
    build_seconds: float = 0.0
    update_seconds: float = 0.0
    jit_seconds: float = 0.0
    kernels: dict = field(default_factory=dict)

    def line(self) -> str:
        frames = len(self.rendered)
        per_frame = self.total_seconds / max(frames, 1)
        # Absolute: the default folder is relative to where crackle ran, which a log does not show.
        where = Path(self.out_dir or (self.paths[0].parent if self.paths else ".")).absolute()
        names = f"{self.paths[0].name} .. {self.paths[-1].name}" if self.paths else "no frames"
        if not frames and self.skipped and not self.failed:
            return (
                f"nothing to render: all {len(self.skipped)} frame(s) in {where}/ ({names}) were up to date and "
                f"skipped (--force renders them again), {self.total_seconds:.1f} s"
            )
        denoised = f", denoise {self.denoise_seconds / max(frames, 1):.2f} s" if self.denoise_seconds else ""
        skipped = f"; {len(self.skipped)} frame(s) already up to date, skipped" if self.skipped else ""
        failed = f"; {len(self.failed)} frame(s) FAILED: {', '.join(str(f) for f, _ in self.failed)}" if self.failed else ""
        return (
            f"wrote {frames} frame(s) to {where}/ ({names}) with {self.variant}: {per_frame:.2f} s per frame "
            f"(render {self.render_seconds / max(frames, 1):.2f} s, "
            f"geometry {self.geometry_seconds / max(frames, 1):.2f} s"
            f"{denoised}), {self.total_seconds:.1f} s in all{skipped}{failed}"
        )

    def as_json(self) -> dict:
        """The ``--json`` line of ``crackle render``."""
        return {
            "command": "render",
            "output": str(self.out_dir),
            "variant": self.variant,
            "frames": {"rendered": len(self.rendered), "skipped": len(self.skipped), "failed": len(self.failed)},
            "failed": [{"frame": frame, "error": message} for frame, message in self.failed],
            "notices": list(self.notices),
            "cache": self.cache,
            "seconds": {
                "prepare": round(self.prepare_seconds, 4),
                "geometry": round(self.geometry_seconds, 4),
                "render": round(self.render_seconds, 4),
                "denoise": round(self.denoise_seconds, 4),
                "write": round(self.write_seconds, 4),
                "total": round(self.total_seconds, 4),
                "scene_build": round(self.build_seconds, 4),
                "mesh_update": round(self.update_seconds, 4),
                "jit_compile": round(self.jit_seconds, 4),
            },
            "kernels": {"launched": 0, "compiled": 0, "from_disk": 0, "compiled_at": [], **self.kernels},
        }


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


class SequenceWriteError(OutputError):
    """A frame could not be written (a full disk, a folder gone): the sequence stopped there.
    ``summary`` says what was written before it."""

    def __init__(self, problems: str, summary: SequenceSummary) -> None:
        super().__init__(problems)
        self.summary = summary


class FrameWriter:
    """Writes EXRs on a background thread while the next frame is computed and rendered: OpenEXR
    compresses without holding the GIL, so the write overlaps with the render. ``written`` lists
    the frames whose files are on disk, whole; a failed write is raised (as
    :class:`~pipeline.atomic.OutputError`, naming the file) by the next :meth:`submit` or by
    :meth:`close`."""

    def __init__(self) -> None:
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="exr")
        self._pending: list[tuple[int, Future]] = []
        self.written: list[int] = []

    def _settle(self, keep: int) -> None:
        """Wait for all but the newest ``keep`` writes, and take every finished one; raise the
        first failure."""
        while self._pending and (len(self._pending) > keep or self._pending[0][1].done()):
            number, future = self._pending.pop(0)
            future.result()
            self.written.append(number)

    def submit(self, number: int, path: Path, layers: dict[str, np.ndarray], attributes: dict) -> None:
        """Queue one frame's write; first wait for the one before and raise any failure, so a full
        disk stops the sequence within a frame of where it happened (instead of rendering every
        frame and failing at the end) and at most two frames wait in memory."""
        self._settle(keep=1)
        self._pending.append((number, self._pool.submit(write_exr, path, layers, attributes)))

    def close(self) -> None:
        """Wait for every write; raise the first failure (after the others have finished)."""
        try:
            self._settle(keep=0)
        finally:
            for number, future in self._pending:  # after a failure: let the rest finish, count them
                if future.exception() is None:
                    self.written.append(number)
            self._pending = []
            self._pool.shutdown(wait=True)


def output_path(scene: Scene, out_dir: Path, frame: int) -> Path:
    """``<out>/<scene>.<frame:04d>.exr``."""
    return Path(out_dir) / f"{scene.name}.{frame:04d}.exr"


def frame_layers(scene: Scene, denoised: bool) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The layers the renderer must produce, and those written to the EXR (besides the beauty)."""
    written = tuple(scene.render.aovs)
    produced = tuple(dict.fromkeys(written + (DENOISER_GUIDES if denoised else ())))
    return produced, written


def _sample_counts(renderer: Renderer) -> tuple[int, int | None]:
    """The beauty's samples per pixel and the layers' (None: the beauty's) of a renderer."""
    settings = renderer.settings()
    return int(settings["spp"]), (int(settings["guideSpp"]) if "guideSpp" in settings else None)


def moment_variances(rendered: RenderedFrame, spp: int, guide_spp: int | None = None) -> dict[str, np.ndarray]:
    """Each layer's noise from a render with second moments (``moments=True``).

    Args:
        spp: the beauty's samples per pixel; ``guide_spp`` the layers' (their own pass), ``spp``
            when None.

    Returns:
        Layer name (see :data:`pipeline.layers.VARIANCE_OF`) -> ``(h, w, c)`` float32 variance of
        each pixel's mean, ``(E[x^2] - E[x]^2) / (n - 1)`` over its ``n`` samples (box filter:
        the film's value is the samples' mean); ``n - 1`` degrees of freedom. Stratified samplers
        make it an overestimate, which a comparison can afford (it errs towards "noise").
    """
    means = {"beauty": rendered.beauty[..., :3], **rendered.layers}

    def variance(name: str, second: np.ndarray) -> np.ndarray:
        count = max(int(spp if name == "beauty" or guide_spp is None else guide_spp), 2)
        return (np.maximum(second - means[name].astype(np.float64) ** 2, 0.0) / (count - 1)).astype(np.float32)

    return {VARIANCE_OF[name]: variance(name, second) for name, second in rendered.moments.items() if name in VARIANCE_OF}


def finish_frame(
    scene: Scene,
    renderer: Renderer,
    rendered,
    number: int,
    time_s: float,
    seed: int,
    denoised: bool,
    variances: dict[str, np.ndarray] | None = None,
    pieces: dict[str, tuple[int, ...]] | None = None,
    drawn: dict[str, str] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, int | float | str], float]:
    """The layers and header of one rendered frame (denoising it when asked), and the denoise seconds.

    Args:
        variances: the frame's noise from :func:`moment_variances` (reference renders), written
            for the layers the file carries.
        pieces: the frame's objects' named pieces (:func:`pipeline.render.cryptomatte.named_pieces`),
            which the ID mattes name.
        drawn: how each crack of the objects that may draw maps was drawn (:func:`drawn_cracks`).
    """
    _, written = frame_layers(scene, denoised)
    layers: dict[str, np.ndarray] = {name: rendered.layers[name] for name in written if name not in RANKED}
    mattes: dict[str, str] = {}
    if "cryptomatte" in written:
        crypto_layers, mattes = frame_mattes(scene, rendered.layers["cryptomatte"], pieces)
        layers.update(crypto_layers)
    for name in ("beauty",) + tuple(written):
        if variances and VARIANCE_OF.get(name) in variances:
            layers[VARIANCE_OF[name]] = variances[VARIANCE_OF[name]]
    seconds = 0.0
    if denoised:
        began = time.perf_counter()
        clean = denoise(rendered.beauty[..., :3], rendered.layers["albedo"], rendered.layers["N"], scene.render.denoise_quality)
        seconds = time.perf_counter() - began
        layers["beauty"] = np.concatenate([clean, rendered.beauty[..., 3:]], axis=-1)
        layers["noisy"] = rendered.beauty
    else:
        layers["beauty"] = rendered.beauty
    space = scene.render.color_space
    if space != RENDERED:
        layers = in_color_space(layers, space)
    attributes: dict[str, int | float | str | tuple[float, ...]] = {
        "frame": number,
        "fps": float(scene.render.fps),
        "time": float(time_s),
        "software": f"crackle {__version__}",
        "seed": seed,
        "scene": scene.name,
        "sceneHash": scene.digest,
        "denoiser": denoiser_description(scene.render.denoise_quality) if denoised else "none",
        "layers": ("RGBA=denoised beauty; noisy.RGBA=raw render" if denoised else "RGBA=raw render")
        + "".join(f"; {name}" for name in written),
    }
    attributes.update(renderer.settings())
    attributes.update(mattes)
    if drawn:
        attributes["crackLod"] = json.dumps(drawn, sort_keys=True, separators=(",", ":"))
    attributes["colorSpace"] = COLOR_SPACES[space].name
    attributes["chromaticities"] = COLOR_SPACES[space].chromaticities
    if variances:
        attributes["variance"] = (
            "variance.* = variance of each pixel's mean from its samples' second moments, (E[x^2] - E[x]^2) / (spp - 1)"
        )
    return layers, attributes, seconds


def drawn_cracks(objects: Sequence[ObjectFrame]) -> dict[str, str]:
    """``<object>.cracks[k]`` -> ``geometry`` or ``maps``: how each crack of the frame's objects
    that may draw maps was drawn (issue 39; the EXR header's ``crackLod``)."""
    return {f"{item.name}.cracks[{k}]": how for item in objects for k, how in enumerate(item.drawn)}


#: The layers that hold colours (RGB first), converted to a frame's colour space; the others are data.
COLOUR_LAYERS = ("beauty", "noisy", "albedo")


def in_color_space(layers: dict[str, np.ndarray], space: str) -> dict[str, np.ndarray]:
    """A frame's layers with its colours in ``space`` (a key of :data:`COLOR_SPACES`; the
    renderer's are linear Rec.709): the colour layers' RGB converted by OpenColorIO, alpha kept,
    their variances through the squared matrix (exact for independent channels); data layers
    (normals, depth, masks, mattes) as they are."""
    converted_layers = dict(layers)
    squared = conversion_matrix(space) ** 2
    for name in COLOUR_LAYERS:
        if name in layers:
            values = layers[name]
            rgb = converted(values[..., :3], space)
            converted_layers[name] = np.concatenate([rgb, values[..., 3:]], axis=-1) if values.shape[-1] > 3 else rgb
        noise = VARIANCE_OF.get(name)
        if noise in layers and name != "noisy":
            converted_layers[noise] = (layers[noise].astype(np.float64) @ squared.T).astype(np.float32)
    return converted_layers


def render_key_settings(
    variant: str,
    resolution: tuple[int, int] | None,
    spp: int | None,
    denoised: bool,
    backend: str = "mitsuba",
    variance: bool = False,
) -> dict:
    """What a render adds to the scene in a frame's render key (see ``SceneGraph.render_key``)."""
    settings = {"variant": variant, "resolution": resolution, "spp": spp, "denoise": denoised, "backend": backend}
    if variance:  # only then: plain renders keep the keys they had
        settings["variance"] = True
    return settings


def recorded_render_key(path: Path) -> str | None:
    """The ``renderKey`` of the frame at ``path`` once the whole file is read and its pixels match
    its checksum (None: no file, not ours, truncated or damaged: the frame is rendered again)."""
    header = verified_frame(Path(path))
    value = header.get("renderKey") if header else None
    return value if isinstance(value, str) else None


def render_sequence(
    scene: Scene,
    request: RenderRequest,
    atlas: Atlas | None = None,
    cache: StageCache | None = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> SequenceSummary:
    """Render ``request``'s frames of ``scene`` into its folder.

    A frame whose EXR exists and records the same ``renderKey`` (see
    :meth:`pipeline.stages.graph.SceneGraph.render_key`) is skipped unless ``request.force``; so a
    rerun after a crash renders only what is missing, and several processes may render chunks
    of one sequence into one folder (each file appears whole, by rename).

    Args:
        scene: the validated scene.
        request: frames, folder, variant, overrides and how to go about it (see :class:`RenderRequest`).
        atlas: where templates come from.
        cache: the stage cache (None: compute everything, keep nothing).
        progress: called after each frame with (done, total, message).

    Raises:
        SceneError: the scene's geometry cannot be prepared (whatever ``keep_going`` says).
        SequenceWriteError: a frame could not be written (whatever ``keep_going`` says): the
            sequence stops there, and the error's ``summary`` says what was written before.
    """
    frames, out_dir, variant, resolution, spp = (
        request.frames,
        request.out_dir,
        request.variant,
        request.resolution,
        request.spp,
    )
    denoise_frames, backend, force, keep_going, threads, variance = (
        request.denoise,
        request.backend,
        request.force,
        request.keep_going,
        request.threads,
        request.variance,
    )
    started = time.perf_counter()
    denoised = scene.render.denoise if denoise_frames is None else denoise_frames
    graph = SceneGraph(scene, atlas or Atlas.default(), cache or StageCache(None))
    produced, _ = frame_layers(scene, denoised)
    width, height = resolution or scene.render.resolution
    too_large = film_memory_problem(width, height, produced, variance)
    if too_large:  # before any geometry or render: the renderer would crash (or the machine swap) otherwise
        raise RenderError(f"--resolution {width}x{height}: {too_large}")
    settings = render_key_settings(variant, resolution, spp, denoised, backend, variance)
    numbers = list(range(frames[0], frames[1] + 1))
    remove_stale_temporaries(Path(out_dir))  # a killed render's half-written frames, even if nothing is left to write
    writer = FrameWriter()
    renderer: Renderer | None = None
    prepare_seconds = geometry_seconds = render_seconds = denoise_seconds = write_seconds = 0.0
    build_seconds = update_seconds = jit_seconds = 0.0
    built = False  # whether the renderer has rendered (so built its scene) yet
    kernels: dict = {"launched": 0, "compiled": 0, "from_disk": 0, "compiled_at": []}
    skipped: list[int] = []
    failed: list[tuple[int, str]] = []
    write_error: OutputError | None = None
    removed: dict[int, tuple[float, int]] = {}  # object -> (largest share its cracks remove, at frame)
    try:
        for done, number in enumerate(numbers, start=1):
            path = output_path(scene, out_dir, number)
            key = graph.render_key(number, settings)
            if not force and recorded_render_key(path) == key:
                skipped.append(number)
                if progress:
                    progress(done, len(numbers), f"frame {number} up to date, skipped")
                continue
            try:
                t = scene.frame_time(number)
                began = time.perf_counter()
                objects = graph.objects_at(number)
                for index, share in graph.removed_shares(objects).items():
                    if share > REMOVED_NOTICE_FRACTION and share > removed.get(index, (0.0, 0))[0]:
                        removed[index] = (share, number)
                geometry_seconds += time.perf_counter() - began
                if renderer is None:
                    began = time.perf_counter()
                    renderer = open_renderer(scene, produced, variant, resolution, spp, backend, threads, variance)
                    prepare_seconds += time.perf_counter() - began
                seed = scene.frame_seed(number)
                frame = renderer.render(objects, t, seed)
                if built:
                    update_seconds += frame.build_seconds
                else:  # the renderer's first frame built its whole scene
                    build_seconds += frame.build_seconds
                    built = True
                jit_seconds += frame.kernels.compile_seconds
                kernels["launched"] += frame.kernels.launched
                kernels["compiled"] += frame.kernels.compiled
                kernels["from_disk"] += frame.kernels.from_disk
                if frame.kernels.render_compiled:
                    kernels["compiled_at"].append(number)
                variances = moment_variances(frame, *_sample_counts(renderer)) if variance else None
                render_seconds += frame.seconds
                layers, attributes, seconds = finish_frame(
                    scene, renderer, frame, number, t, seed, denoised, variances, named_pieces(objects), drawn_cracks(objects)
                )
                attributes["renderKey"] = key
                denoise_seconds += seconds
                wrote = time.perf_counter()
                writer.submit(number, path, layers, attributes)
                release_free_memory()
                write_seconds += time.perf_counter() - wrote
            except OutputError as error:  # a write failed (this frame's or the one before): stop here
                write_error = error
                break
            except (SceneError, KeyboardInterrupt):
                raise
            except Exception as error:
                if not keep_going:
                    raise
                failed.append((number, f"{type(error).__name__}: {error}".splitlines()[0]))
                if progress:
                    progress(done, len(numbers), f"frame {number} FAILED")
                continue
            if progress:
                progress(done, len(numbers), f"frame {number} ({frame.seconds:.2f} s render)")
    except SceneError as error:  # the first geometry problem met: report every one, as validate does
        raise graph.every_problem(error) from None
    finally:
        try:
            writer.close()
        except OutputError as error:
            write_error = write_error or error
        if renderer is not None:
            renderer.close()
    rendered = sorted(writer.written)
    done_numbers = set(rendered) | set(skipped)
    paths = tuple(output_path(scene, out_dir, n) for n in numbers if n in done_numbers)
    notices = tuple(
        f"{scene.path}: objects[{index}] ({scene.objects[index].name}): at frame {frame} its cracks remove "
        f"{100 * share:.1f} % of its volume: cracks this large break it apart rather than crack it; a "
        "smaller scale or depth keeps it whole"
        for index, (share, frame) in sorted(removed.items())
    )
    summary = SequenceSummary(
        paths,
        variant,
        prepare_seconds,
        geometry_seconds,
        render_seconds,
        denoise_seconds,
        write_seconds,
        time.perf_counter() - started,
        tuple(rendered),
        tuple(skipped),
        tuple(failed),
        graph.cache.stats.as_dict(),
        Path(out_dir),
        notices,
        build_seconds,
        update_seconds,
        jit_seconds,
        kernels,
    )
    if write_error is not None:
        raise SequenceWriteError(
            f"{write_error}; stopped there: {len(rendered)} frame(s) written to {out_dir}/ "
            f"before it ({', '.join(map(str, rendered)) or 'none'}); free space or choose another "
            "--out, then render again (frames on disk are kept)",
            summary,
        )
    return summary
