"""Pictures people can look at, from EXR frames: one picture, a contact sheet, a movie (issue 13, part 2).

The last stage of the data flow (... -> EXR -> preview), numpy, imageio and Pillow only. A frame's
layer becomes an 8-bit picture through a documented view:

* ``beauty`` and ``noisy``: linear RGB times ``2^exposure``, then the **view transform**:
  ``srgb`` (clip to [0, 1], the sRGB transfer curve: what ``crackle diff`` shows) or ``aces2``
  (OpenColorIO's built-in ACES 2.0 config, its SDR 100-nit Rec.709 view of the sRGB display:
  highlights roll off instead of clipping, for looking at bright glass and sun-lit ice);
  ``filmic`` is that view too (it was a fit of the ACES 1 tone curve typed here). A frame written
  in ACEScg (its ``colorSpace`` header) is brought back to linear Rec.709 first;
* ``albedo``: reflectance in [0, 1], sRGB-encoded (exposure and view do not apply);
* ``N``: ``0.5 + 0.5 N`` per channel, the usual normal-map colours (black: nothing hit);
* ``depth``: white near, dark far, over the depth range of the first frame's hits (1st to 99th
  percentile), the same range for every frame so that a movie does not flicker; black: nothing hit;
* ``crack``: the crack mask as grey.

Files are written whole (a temporary name, then a rename).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.atomic import replacing
from pipeline.errors import CrackleError
from pipeline.render.color import COLOR_SPACES, RENDERED, converted, displayed
from pipeline.render.exr import read_exr

VIEWS = ("srgb", "aces2", "filmic")
PREVIEW_LAYERS = ("beauty", "noisy", "albedo", "N", "depth", "crack")
SUFFIXES = (".png", ".gif", ".mp4")
LAYER_CHANNELS = {
    "beauty": ("R", "G", "B"),
    "noisy": ("noisy.R", "noisy.G", "noisy.B"),
    "albedo": ("albedo.R", "albedo.G", "albedo.B"),
    "N": ("N.X", "N.Y", "N.Z"),
    "depth": ("depth.Z",),
    "crack": ("crack.Y",),
}


class PreviewError(CrackleError):
    """Frames cannot be previewed (no frames, a missing layer, an output crackle cannot write)."""


#: Exposure in stops a preview takes: 2**64 already turns the dimmest half-float white.
MAX_EXPOSURE = 64.0
#: Movie frame rates a preview writes (GIF stores delays in hundredths of a second; players take
#: H.264 up to a few hundred).
MIN_FPS, MAX_FPS = 0.1, 240.0
#: Most columns of a contact sheet.
MAX_COLUMNS = 256


def settings_problems(settings: PreviewSettings) -> list[str]:
    """Why ``settings`` cannot be honoured, each naming its option (empty when they can)."""
    problems = []
    if not (math.isfinite(settings.exposure) and abs(settings.exposure) <= MAX_EXPOSURE):
        problems.append(f"--exposure {settings.exposure:g}: give a number of stops from -{MAX_EXPOSURE:g} to {MAX_EXPOSURE:g}")
    if settings.fps is not None and not (math.isfinite(settings.fps) and MIN_FPS <= settings.fps <= MAX_FPS):
        problems.append(f"--fps {settings.fps:g}: give a frame rate from {MIN_FPS:g} to {MAX_FPS:g}")
    if settings.columns is not None and not 1 <= settings.columns <= MAX_COLUMNS:
        problems.append(f"--columns {settings.columns}: give 1 to {MAX_COLUMNS} columns")
    return problems


@dataclass(frozen=True)
class PreviewSettings:
    """How frames are shown. ``exposure`` in stops; ``columns`` of a contact sheet (None: about square)."""

    layer: str = "beauty"
    exposure: float = 0.0
    view: str = "srgb"
    columns: int | None = None
    fps: float | None = None


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """The sRGB transfer curve of values in [0, 1] (clipped first)."""
    x = np.clip(linear, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def to_8bit(values: np.ndarray) -> np.ndarray:
    return np.round(np.clip(values, 0.0, 1.0) * 255).astype(np.uint8)


def view_rgb(rgb: np.ndarray, exposure: float = 0.0, view: str = "srgb") -> np.ndarray:
    """Linear RGB ``(h, w, 3)`` as an 8-bit display picture through the view transform."""
    scaled = np.nan_to_num(np.asarray(rgb, dtype=np.float64), nan=0.0, posinf=1e6, neginf=0.0) * 2.0**exposure
    if view in ("aces2", "filmic"):
        return to_8bit(displayed(scaled))  # already encoded for the display
    return to_8bit(srgb_encode(scaled))


def layer_picture(
    channels: dict[str, np.ndarray],
    settings: PreviewSettings,
    depth_range: tuple[float, float] | None,
    path: Path,
    color_space: str = RENDERED,
) -> np.ndarray:
    """One frame's layer (see the module docstring) as an 8-bit ``(h, w, 3)`` picture;
    ``color_space`` is the frame's (a key of :data:`pipeline.render.color.COLOR_SPACES`).

    Raises:
        PreviewError: the frame lacks the layer.
    """
    names = LAYER_CHANNELS[settings.layer]
    if not all(name in channels for name in names):
        hint = (
            "it was not denoised: the raw render is the beauty"
            if settings.layer == "noisy"
            else f"render with render.aovs including {settings.layer!r}"
        )
        raise PreviewError(f"{path}: has no {settings.layer} layer ({', '.join(names)}); {hint}")
    values = np.stack([np.asarray(channels[name], dtype=np.float64) for name in names], axis=-1)
    if settings.layer in ("beauty", "noisy", "albedo") and color_space != RENDERED:
        values = converted(values, RENDERED, color_space).astype(np.float64)
    if settings.layer in ("beauty", "noisy"):
        return view_rgb(values, settings.exposure, settings.view)
    if settings.layer == "albedo":
        return to_8bit(srgb_encode(values))
    if settings.layer == "N":
        hit = np.any(values != 0, axis=-1, keepdims=True)
        return to_8bit(np.where(hit, 0.5 + 0.5 * values, 0.0))
    if settings.layer == "depth":
        depth = values[..., 0]
        near, far = depth_range or (0.0, 1.0)
        shade = np.where(depth > 0, 1.0 - 0.85 * np.clip((depth - near) / max(far - near, 1e-12), 0.0, 1.0), 0.0)
        return to_8bit(np.repeat(shade[..., None], 3, axis=-1))
    return to_8bit(np.repeat(values, 3, axis=-1))


def depth_range_of(channels: dict[str, np.ndarray]) -> tuple[float, float] | None:
    depth = np.asarray(channels.get("depth.Z", np.zeros((1, 1))), dtype=np.float64)
    hits = depth[depth > 0]
    if hits.size == 0:
        return None
    near, far = np.percentile(hits, [1, 99])
    return float(near), float(max(far, near + 1e-9))


def frames_of(source: Path) -> list[tuple[int | None, Path]]:
    """The frames of an EXR file or a folder of them, by frame number.

    Raises:
        PreviewError: no such file or folder, or a folder without ``.exr`` frames.
    """
    from pipeline.render.exr import frame_files

    source = Path(source)
    if source.is_file():
        from pipeline.render.exr import FRAME_NUMBER

        match = FRAME_NUMBER.search(source.name)
        return [(int(match.group(1)) if match else None, source)]
    if not source.is_dir():
        raise PreviewError(f"{source}: no such file or folder; give an EXR frame or a folder of them (crackle render output)")
    files = frame_files(source)
    if not files:
        raise PreviewError(f"{source}: holds no .exr frames; render some with: crackle render SCENE --out {source}")
    return [
        (key if isinstance(key, int) else None, path)
        for key, path in sorted(files.items(), key=lambda item: (isinstance(item[0], str), item[0]))
    ]


def _read(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    try:
        return read_exr(path)
    except Exception as error:  # OpenEXR raises plain exceptions for unreadable files
        raise PreviewError(f"{path}: cannot read it as an EXR frame ({error})") from None


def frame_color_space(header: dict) -> str:
    """The colour space a frame's header names (``colorSpace``; linear Rec.709 without one)."""
    named = {space.name: key for key, space in COLOR_SPACES.items()}
    return named.get(str(header.get("colorSpace", "")), RENDERED)


def labelled(picture: np.ndarray, label: str) -> np.ndarray:
    """``picture`` with ``label`` on a strip below it (Pillow's built-in font)."""
    from PIL import Image, ImageDraw, ImageFont

    h, w = picture.shape[:2]
    size = max(10, min(24, w // 12))
    strip = max(14, int(size * 1.5))
    canvas = Image.new("RGB", (w, h + strip), (24, 24, 24))
    canvas.paste(Image.fromarray(picture), (0, 0))
    draw = ImageDraw.Draw(canvas)
    font = ImageFont.load_default(size=size)
    draw.text((4, h + (strip - size) // 2), label, fill=(235, 235, 235), font=font)
    return np.asarray(canvas)


def contact_sheet(pictures: Sequence[np.ndarray], labels: Sequence[str], columns: int | None = None, gap: int = 4) -> np.ndarray:
    """Labelled pictures (each ``(h, w, 3)``, any sizes) in a grid, ``columns`` wide (None: about square)."""
    tiles = [labelled(p, text) for p, text in zip(pictures, labels)]
    columns = columns or max(1, math.ceil(math.sqrt(len(tiles))))
    rows = math.ceil(len(tiles) / columns)
    tile_h, tile_w = max(t.shape[0] for t in tiles), max(t.shape[1] for t in tiles)
    sheet = np.full((rows * tile_h + (rows + 1) * gap, columns * tile_w + (columns + 1) * gap, 3), 12, dtype=np.uint8)
    for k, tile in enumerate(tiles):
        r, c = divmod(k, columns)
        y, x = gap + r * (tile_h + gap), gap + c * (tile_w + gap)
        sheet[y : y + tile.shape[0], x : x + tile.shape[1]] = tile
    return sheet


def _even(picture: np.ndarray) -> np.ndarray:
    """Padded (edge pixels repeated) to even sizes: H.264 in yuv420p needs them."""
    h, w = picture.shape[:2]
    return np.pad(picture, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


def write_png(path: Path, picture: np.ndarray) -> Path:
    import imageio.v3 as imageio

    with replacing(Path(path)) as temporary:
        imageio.imwrite(temporary, picture, extension=".png")
    return Path(path)


def write_movie(path: Path, pictures: Sequence[np.ndarray], fps: float) -> Path:
    """An MP4 (H.264 through imageio-ffmpeg's own ffmpeg) or a looping GIF."""
    import imageio.v2 as imageio_v2
    import imageio.v3 as imageio

    path = Path(path)
    with replacing(path) as temporary:
        if path.suffix.lower() == ".gif":
            imageio.imwrite(temporary, np.stack(pictures), extension=".gif", duration=1000.0 / fps, loop=0)
        else:
            writer = imageio_v2.get_writer(
                str(temporary),
                format="FFMPEG",
                mode="I",
                fps=fps,
                codec="libx264",
                pixelformat="yuv420p",
                macro_block_size=1,
                quality=8,
                output_params=["-movflags", "+faststart"],
            )
            try:
                for picture in pictures:
                    writer.append_data(_even(picture))
            finally:
                writer.close()
        check_movie(temporary, len(pictures), path)  # before the rename: a failed movie replaces nothing
    return path


def header_fps(header: dict, path: Path) -> float:
    """The frame rate a frame's header records (24 when it records none).

    Raises:
        PreviewError: a rate that is not a number from :data:`MIN_FPS` to :data:`MAX_FPS`.
    """
    value = header.get("fps", 24.0)
    try:
        fps = float(value)
    except (TypeError, ValueError):
        fps = math.nan
    if not (math.isfinite(fps) and MIN_FPS <= fps <= MAX_FPS):
        raise PreviewError(
            f"{path}: its header's fps is {str(value)[:40]}, not a frame rate from {MIN_FPS:g} to "
            f"{MAX_FPS:g}; give the movie's rate with --fps"
        )
    return fps


def check_movie(path: Path, frames: int, named: Path | None = None) -> None:
    """Read back the movie just written (at ``path``; ``named``: the output it becomes): a file of
    no bytes or of no frames is an error, not a success (ffmpeg can exit cleanly having written
    nothing).

    Raises:
        PreviewError: the file is empty or holds no frame.
    """
    import imageio.v3 as imageio

    size = path.stat().st_size if path.is_file() else 0
    count = 0
    if size:
        try:
            count = sum(1 for _ in imageio.imiter(path, plugin="FFMPEG" if path.suffix.lower() == ".mp4" else None))
        except Exception:
            count = 0
    if count == 0:
        raise PreviewError(
            f"-o {named or path}: the movie came out empty ({size} bytes, no readable frame of {frames}); "
            "nothing was kept. Try a .gif, or check the frames and --fps"
        )


def preview(
    source: Path,
    out: Path,
    settings: PreviewSettings = PreviewSettings(),
    sheet: bool = False,
    frames: tuple[int, int] | None = None,
    progress: Callable[[int, int, str], None] | None = None,
) -> dict:
    """Write ``out`` (``.png``: a picture, or with ``sheet`` a contact sheet; ``.gif``/``.mp4``: a movie).

    Args:
        source: an EXR frame or a folder of frames.
        frames: only these frame numbers of a folder (inclusive).
        progress: called after each frame read with (done, total, message).

    Returns:
        What was written: ``{"output", "frames", "size": [w, h], "kind"}``.

    Raises:
        PreviewError: see :func:`frames_of`; a folder to a single ``.png`` without ``sheet``; a frame
            without the layer; frames of different sizes in a movie; an unknown output suffix.
    """
    out = Path(out)
    if out.suffix.lower() not in SUFFIXES:
        raise PreviewError(f"-o {out}: write a .png (a picture or, with --sheet, a contact sheet), a .gif or an .mp4")
    if settings.layer not in PREVIEW_LAYERS:
        raise PreviewError(f"--layer {settings.layer!r}: one of {', '.join(PREVIEW_LAYERS)}")
    problems = settings_problems(settings)
    if problems:
        raise PreviewError(problems)
    listed = frames_of(source)
    if frames is not None:
        listed = [(n, p) for n, p in listed if n is not None and frames[0] <= n <= frames[1]]
        if not listed:
            raise PreviewError(f"{source}: no frame numbered {frames[0]}..{frames[1]}")
    kind = "movie" if out.suffix.lower() in (".gif", ".mp4") else ("sheet" if sheet else "picture")
    if kind == "picture" and len(listed) > 1:
        raise PreviewError(
            f"{source}: holds {len(listed)} frames; give --sheet for a contact sheet of them, "
            f"a .gif or .mp4 for a movie, or one EXR file for one picture"
        )
    pictures, labels = [], []
    depth_range = None
    fps = settings.fps
    for done, (number, path) in enumerate(listed, start=1):
        channels, header = _read(path)
        if depth_range is None and settings.layer == "depth":
            depth_range = depth_range_of(channels)
        if fps is None:
            fps = header_fps(header, path) if kind == "movie" else None
        pictures.append(layer_picture(channels, settings, depth_range, path, frame_color_space(header)))
        labels.append(f"frame {number}" if number is not None else path.stem)
        if progress:
            progress(done, len(listed), f"read {path.name}")
    if kind == "movie" and len({p.shape for p in pictures}) > 1:
        raise PreviewError(f"{source}: its frames have different sizes; a movie needs one size (render them at one --resolution)")
    if kind == "movie":
        write_movie(out, pictures, fps or 24.0)
        size = pictures[0].shape[1::-1]
    else:
        image = contact_sheet(pictures, labels, settings.columns) if kind == "sheet" else pictures[0]
        write_png(out, image)
        size = image.shape[1::-1]
    return {
        "command": "preview",
        "output": str(out),
        "kind": kind,
        "frames": len(pictures),
        "size": [int(s) for s in size],
        "fps": fps if kind == "movie" else None,
    }
