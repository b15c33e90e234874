"""The interface between the sequence loop and a renderer backend.

The loop hands a backend the scene (once) and each frame's posed geometry; the backend returns
images as numpy arrays. Nothing here imports a renderer: :func:`open_renderer` imports the chosen
backend only when it is asked for, so a second backend plugs in by adding one entry to
:data:`BACKENDS` and a module with a class that implements :class:`Renderer`.
"""

from __future__ import annotations

import importlib
import inspect
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from pipeline.errors import CrackleError
from pipeline.geometry.object_frame import ObjectFrame
from pipeline.scene.model import Scene


class RenderError(CrackleError):
    """Rendering cannot proceed (no usable backend or variant, a failed render)."""


@dataclass(frozen=True)
class KernelStats:
    """The kernels a frame's render launched (a JIT backend's; zeros elsewhere).

    Attributes:
        launched: kernels run (the render's and the small ones around it).
        compiled: kernels compiled from scratch (not in memory, not in the on-disk kernel cache).
        from_disk: kernels loaded from the on-disk kernel cache (``~/.drjit``).
        compile_seconds: time spent making them: code generation plus the backend's compile or load.
        render_compiled: of ``compiled``, the render kernels (one launch per sample pass, the
            beauty's and the guides', thousands of operations and seconds to compile); the rest
            are the small kernels of a scene update (milliseconds), which a frame may compile the
            first time it changes something.
    """

    launched: int = 0
    compiled: int = 0
    from_disk: int = 0
    compile_seconds: float = 0.0
    render_compiled: int = 0


@dataclass(frozen=True)
class RenderedFrame:
    """One frame as arrays.

    Attributes:
        beauty: ``(h, w, 4)`` float32 linear RGBA, as rendered (before any denoising).
        layers: layer name (see :mod:`pipeline.layers`) -> ``(h, w, c)`` float32.
        seconds: wall time of the render itself.
        moments: asked for (``moments=True``): layer name (``beauty`` for the RGB) -> ``(h, w, c)``
            float32 mean of the squared sample values, the second moment beside each pixel's mean.
        build_seconds: wall time of handing the frame to the renderer before it rendered (the
            whole scene on the first frame, the meshes and camera that changed after it).
        kernels: what the frame's render compiled (:class:`KernelStats`).
        guide_seconds: wall time of the auxiliary layers' own pass, a part of ``seconds``.
    """

    beauty: np.ndarray
    layers: dict[str, np.ndarray] = field(default_factory=dict)
    seconds: float = 0.0
    moments: dict[str, np.ndarray] = field(default_factory=dict)
    build_seconds: float = 0.0
    kernels: KernelStats = field(default_factory=KernelStats)
    guide_seconds: float = 0.0


class Renderer(Protocol):
    """What a backend provides. One instance renders the frames of one scene, in any order."""

    def settings(self) -> dict[str, str | int | float]:
        """What this renderer does, as EXR header values: at least ``renderer``, ``variant``,
        ``sampler``, ``spp`` (the count actually used), ``integrator``, ``maxDepth``."""

    def render(self, objects: Sequence[ObjectFrame], time: float, seed: int) -> RenderedFrame:
        """Render one frame of ``objects`` (world space) at ``time`` seconds with sampler ``seed``."""

    def close(self) -> None:
        """Release what the renderer holds."""


#: Memory a render takes, measured with Mitsuba's llvm_ad_rgb on this project's machines (peak
#: resident memory of one frame of the tiny ice field, denoised, every layer: 487 MiB at 500 x 500,
#: 1,143 MiB at 1000 x 1000 with 16 or 64 spp alike, 1,289 MiB with second moments): a base for
#: the libraries and JIT, and bytes per pixel and film channel (second moments add their own).
RENDER_BASE_BYTES = 300 * 2**20
BYTES_PER_PIXEL_CHANNEL = 70
MOMENT_BYTES_PER_PIXEL_CHANNEL = 12
#: Share of the machine's available memory a render may plan to take (the estimate is a fit).
MEMORY_SHARE = 0.8


def film_memory_bytes(width: int, height: int, channels: int, variance: bool = False) -> int:
    """Bytes a ``width x height`` render of ``channels`` film channels (RGBA, the filter weight and
    every layer's) needs, by the fit above; with ``variance`` its second moments too."""
    per_pixel = channels * (BYTES_PER_PIXEL_CHANNEL + (MOMENT_BYTES_PER_PIXEL_CHANNEL if variance else 0))
    return int(RENDER_BASE_BYTES + width * height * per_pixel)


def available_memory() -> int:
    """Bytes of memory available to a new allocation (``MemAvailable``; else all physical memory)."""
    try:
        with open("/proc/meminfo") as stream:
            for line in stream:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def film_memory_problem(
    width: int, height: int, layers: Sequence[str], variance: bool = False, available: int | None = None
) -> str | None:
    """Why a ``width x height`` render with ``layers`` does not fit in this machine's memory (None
    when it does): a 9000 x 9000 film crashed the renderer under 8 GB; this says so first."""
    from pipeline.layers import LAYERS

    channels = 5 + sum(len(LAYERS[name].channels) for name in layers if name in LAYERS)
    needed = film_memory_bytes(width, height, channels, variance)
    available = available_memory() if available is None else available
    if needed <= MEMORY_SHARE * available:
        return None
    per_pixel = (needed - RENDER_BASE_BYTES) / max(width * height, 1)
    side = int(max(MEMORY_SHARE * available - RENDER_BASE_BYTES, 0) / per_pixel) ** 0.5 if per_pixel else 0
    return (
        f"{width} x {height} pixels with {channels} film channels needs about {needed / 2**30:.1f} GiB of memory; "
        f"{available / 2**30:.1f} GiB is available here: render at most about {int(side)} x {int(side)} (or the "
        "same number of pixels), with fewer render.aovs, or on a larger machine"
    )


#: Backend name -> ``module:Class`` implementing :class:`Renderer`.
BACKENDS: dict[str, str] = {"mitsuba": "pipeline.render.mitsuba_backend:MitsubaRenderer"}


def open_renderer(
    scene: Scene,
    layers: Sequence[str],
    variant: str,
    resolution: tuple[int, int] | None = None,
    spp: int | None = None,
    backend: str = "mitsuba",
    threads: int | None = None,
    moments: bool = False,
) -> Renderer:
    """A renderer for ``scene``.

    Args:
        scene: the validated scene.
        layers: the extra layers each frame must carry (names from :data:`pipeline.layers.AOVS`).
        variant: the backend's variant (for Mitsuba: a probed, working one).
        resolution, spp: overrides of the scene's settings.
        backend: a key of :data:`BACKENDS`, or ``"module:Class"`` of a backend outside the table.
        threads: at most this many render threads in this process (None: the backend's default,
            every core); a backend module limits them with its ``limit_threads(n)``.
        moments: each frame also carries its samples' second moments (:attr:`RenderedFrame.moments`),
            for reference renders; a backend that cannot is refused here.
    """
    target = BACKENDS.get(backend, backend if ":" in backend else None)
    if target is None:
        raise RenderError(f"unknown renderer backend {backend!r}; known: {', '.join(BACKENDS)} (or module:Class)")
    module_name, class_name = target.split(":")
    try:
        module = importlib.import_module(module_name)
        renderer_class = getattr(module, class_name)
    except (ImportError, AttributeError) as error:
        raise RenderError(f"renderer backend {backend!r} cannot be loaded: {error}") from None
    if threads is not None and hasattr(module, "limit_threads"):
        module.limit_threads(threads)
    if not moments:
        return renderer_class(scene, tuple(layers), variant, resolution, spp)
    if "moments" not in inspect.signature(renderer_class).parameters:
        raise RenderError(
            f"renderer backend {backend!r} cannot render second moments (no moments argument): "
            "reference sets need them to tell noise from change"
        )
    return renderer_class(scene, tuple(layers), variant, resolution, spp, moments=True)
