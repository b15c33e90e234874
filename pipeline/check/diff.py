"""Comparing rendered frames with reference frames: ``crackle diff A B`` (issue 12, part 1).

A and B are two EXR files, or two folders of frames matched by frame number (the digits before
``.exr``); a frame on one side only is a difference, named.

Per frame and layer:

* ``beauty`` (``R,G,B``): mean **LDR-FLIP** after a fixed view transform (exposure 0, clamped to
  [0, 1], linear in, so FLIP applies its own sRGB transfer) and relative MSE. LDR after a fixed
  view rather than HDR-FLIP: HDR-FLIP tone-maps at a range of exposures chosen from each image's
  own content, so two renders of one scene are judged at different exposures; and it costs several
  LDR evaluations. Our frames are display-referred at exposure 0 (what a look developer sees), and
  the relative MSE catches what the clamp hides (a brighter highlight).
* ``albedo``, ``N``, ``depth``: mean and max absolute error, and the share of pixels beyond the
  layer's tolerance (depth's tolerance is relative to the reference's depth).
* ``crack``: IoU of the masks (> 0.5) and mean absolute difference.

A frame passes when every metric is within its threshold (:class:`Thresholds`, defaults below,
each overridable as ``layer.metric=value``). Numpy and flip-evaluator only: no renderer.
"""

from __future__ import annotations

import dataclasses
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import CrackleError
from pipeline.render.exr import read_exr

FRAME_NUMBER = re.compile(r"(\d+)\.exr$", re.IGNORECASE)


class DiffError(CrackleError):
    """Frames cannot be compared (unreadable, a layer missing, different sizes, a bad threshold)."""


@dataclass(frozen=True)
class Thresholds:
    """Largest values that still pass (smallest, for ``crack.iou``).

    Attributes:
        beauty_flip: mean LDR-FLIP of the beauty.
        beauty_rel_mse: mean of ``(a - b)^2 / (b^2 + 0.01)`` over the beauty's RGB.
        albedo_tolerance, normal_tolerance: absolute error above which a pixel is "off".
        depth_tolerance: relative depth error above which a pixel is "off".
        data_share: share of "off" pixels a data layer may have.
        crack_iou: smallest IoU of the crack masks (1 when both are empty).
        crack_mad: mean absolute difference of the crack masks.
    """

    beauty_flip: float = 0.05
    beauty_rel_mse: float = 0.02
    albedo_tolerance: float = 0.05
    normal_tolerance: float = 0.1
    depth_tolerance: float = 0.01
    data_share: float = 0.01
    crack_iou: float = 0.9
    crack_mad: float = 0.02

    #: ``layer.metric`` (as printed) -> field.
    NAMES = {"beauty.flip": "beauty_flip", "beauty.rel_mse": "beauty_rel_mse", "albedo.tolerance": "albedo_tolerance",
             "N.tolerance": "normal_tolerance", "depth.tolerance": "depth_tolerance", "data.share": "data_share",
             "crack.iou": "crack_iou", "crack.mad": "crack_mad"}

    def with_overrides(self, overrides: list[str]) -> Thresholds:
        """``["beauty.flip=0.08", ...]`` applied.

        Raises:
            DiffError: an unknown name or a value that is not a number >= 0.
        """
        values: dict[str, float] = {}
        for text in overrides:
            name, _, value = text.partition("=")
            if name not in self.NAMES:
                raise DiffError(f"--threshold {text!r}: unknown threshold {name!r}; known: {', '.join(self.NAMES)}")
            try:
                number = float(value)
            except ValueError:
                number = float("nan")
            if not (np.isfinite(number) and number >= 0):
                raise DiffError(f"--threshold {text!r}: the value must be a number >= 0, e.g. {name}=0.05")
            values[self.NAMES[name]] = number
        return dataclasses.replace(self, **values)


@dataclass(frozen=True)
class FrameDiff:
    """One frame compared. ``metrics[layer][metric]``; ``failures`` say which threshold each
    failing metric broke; ``missing`` names the side a frame is missing from (then no metrics)."""

    name: str
    frame: int | None
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)
    failures: tuple[str, ...] = ()
    missing: str | None = None

    @property
    def passed(self) -> bool:
        return not self.failures and self.missing is None

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "frame": self.frame, "passed": self.passed, "missing": self.missing,
                "failures": list(self.failures), "metrics": self.metrics}


@dataclass(frozen=True)
class DiffReport:
    frames: tuple[FrameDiff, ...]
    thresholds: Thresholds
    seconds: float

    @property
    def passed(self) -> bool:
        return all(frame.passed for frame in self.frames)

    def as_dict(self) -> dict[str, Any]:
        compared = [f for f in self.frames if f.missing is None]
        return {"passed": self.passed, "frames": len(self.frames), "failed": sum(not f.passed for f in self.frames),
                "frames_per_second": round(len(compared) / self.seconds, 3) if self.seconds > 0 else None,
                "thresholds": dataclasses.asdict(self.thresholds), "results": [f.as_dict() for f in self.frames]}


def _channels(path: Path) -> dict[str, np.ndarray]:
    try:
        channels, _ = read_exr(path)
    except Exception as error:  # OpenEXR raises plain exceptions for unreadable files
        raise DiffError(f"{path}: cannot read it as an EXR frame ({error}); give crackle render output") from None
    return channels


def _layer(channels: dict[str, np.ndarray], names: tuple[str, ...]) -> np.ndarray | None:
    if not all(name in channels for name in names):
        return None
    return np.stack([np.asarray(channels[name], dtype=np.float32) for name in names], axis=-1)


def ldr_view(rgb: np.ndarray) -> np.ndarray:
    """The fixed view transform of the comparison: exposure 0, clamped to [0, 1] (linear)."""
    return np.clip(np.nan_to_num(rgb, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0).astype(np.float32)


def flip_map(reference: np.ndarray, test: np.ndarray) -> tuple[float, np.ndarray]:
    """Mean LDR-FLIP and the ``(h, w)`` error map of two linear RGB images ``(h, w, 3)``."""
    import flip_evaluator

    error_map, mean, _ = flip_evaluator.evaluate(ldr_view(reference), ldr_view(test), "LDR", inputsRGB=False,
                                                 applyMagma=False)
    return float(mean), np.asarray(error_map, dtype=np.float32).reshape(reference.shape[:2])


DATA_LAYERS = {"albedo": (("albedo.R", "albedo.G", "albedo.B"), "albedo_tolerance"),
               "N": (("N.X", "N.Y", "N.Z"), "normal_tolerance"),
               "depth": (("depth.Z",), "depth_tolerance")}


def compare_frames(reference_path: Path, test_path: Path, thresholds: Thresholds = Thresholds(),
                   frame: int | None = None) -> tuple[FrameDiff, dict[str, np.ndarray]]:
    """Compare one test frame with its reference.

    Returns:
        The frame's result, and pictures for ``-o``: ``reference``, ``test`` (linear RGB) and
        ``error`` (the FLIP map), each ``(h, w[, 3])`` float32.

    Raises:
        DiffError: a file cannot be read, the sizes differ, or the test lacks a layer the reference has.
    """
    reference, test = _channels(reference_path), _channels(test_path)
    ref_rgb, test_rgb = _layer(reference, ("R", "G", "B")), _layer(test, ("R", "G", "B"))
    for path, rgb in ((reference_path, ref_rgb), (test_path, test_rgb)):
        if rgb is None:
            raise DiffError(f"{path}: has no beauty layer (channels R, G, B)")
    if ref_rgb.shape != test_rgb.shape:
        raise DiffError(f"{test_path}: is {test_rgb.shape[1]} x {test_rgb.shape[0]} pixels but its reference "
                        f"{reference_path} is {ref_rgb.shape[1]} x {ref_rgb.shape[0]}: render at the reference's resolution")
    metrics: dict[str, dict[str, float]] = {}
    failures: list[str] = []
    flip, error_map = flip_map(ref_rgb, test_rgb)
    rel_mse = float(np.mean((test_rgb - ref_rgb) ** 2 / (ref_rgb ** 2 + 0.01)))
    metrics["beauty"] = {"flip": round(flip, 5), "rel_mse": round(rel_mse, 6)}
    if flip > thresholds.beauty_flip:
        failures.append(f"beauty.flip {flip:.4f} > {thresholds.beauty_flip}")
    if rel_mse > thresholds.beauty_rel_mse:
        failures.append(f"beauty.rel_mse {rel_mse:.5f} > {thresholds.beauty_rel_mse}")
    for layer, (names, tolerance_field) in DATA_LAYERS.items():
        ref_layer, test_layer = _layer(reference, names), _layer(test, names)
        if ref_layer is None:
            continue
        if test_layer is None:
            raise DiffError(f"{test_path}: has no {layer} layer ({', '.join(names)}) but its reference {reference_path} "
                            "has: render with the reference's render.aovs")
        error = np.abs(test_layer - ref_layer).max(axis=-1)
        tolerance = getattr(thresholds, tolerance_field)
        limit = tolerance * np.maximum(np.abs(ref_layer[..., 0]), 1e-6) if layer == "depth" else tolerance
        share = float(np.mean(error > limit))
        metrics[layer] = {"mean_abs": round(float(error.mean()), 6), "max_abs": round(float(error.max()), 6),
                          "share_off": round(share, 6)}
        if share > thresholds.data_share:
            failures.append(f"{layer}.share_off {share:.4f} > {thresholds.data_share} (pixels off by more than {tolerance})")
    ref_crack, test_crack = _layer(reference, ("crack.Y",)), _layer(test, ("crack.Y",))
    if ref_crack is not None:
        if test_crack is None:
            raise DiffError(f"{test_path}: has no crack layer (crack.Y) but its reference {reference_path} has")
        a, b = ref_crack[..., 0] > 0.5, test_crack[..., 0] > 0.5
        union = np.logical_or(a, b).sum()
        iou = float(np.logical_and(a, b).sum() / union) if union else 1.0
        mad = float(np.mean(np.abs(ref_crack - test_crack)))
        metrics["crack"] = {"iou": round(iou, 5), "mad": round(mad, 6)}
        if iou < thresholds.crack_iou:
            failures.append(f"crack.iou {iou:.3f} < {thresholds.crack_iou}")
        if mad > thresholds.crack_mad:
            failures.append(f"crack.mad {mad:.4f} > {thresholds.crack_mad}")
    pictures = {"reference": ref_rgb, "test": test_rgb, "error": error_map}
    return FrameDiff(test_path.name, frame, metrics, tuple(failures)), pictures


def frame_files(folder: Path) -> dict[int | str, Path]:
    """The EXR files of a folder by frame number (by name when a file has no number)."""
    files: dict[int | str, Path] = {}
    for path in sorted(Path(folder).glob("*.exr")):
        match = FRAME_NUMBER.search(path.name)
        files[int(match.group(1)) if match else path.name] = path
    return files


def diff(reference: Path, test: Path, thresholds: Thresholds = Thresholds(), pictures_to: Path | None = None,
         only: range | None = None) -> DiffReport:
    """Compare two frames or two folders of frames (see the module docstring).

    Args:
        only: compare only these frame numbers of two folders (None: every frame on either side).

    Raises:
        DiffError: a path is missing, one is a file and the other a folder, a folder has no
            frames, or a pair cannot be compared.
    """
    reference, test = Path(reference), Path(test)
    for path in (reference, test):
        if not path.exists():
            raise DiffError(f"{path}: no such file or folder")
    if reference.is_dir() != test.is_dir():
        raise DiffError(f"{reference} and {test}: compare two files or two folders, not one of each")
    started = time.perf_counter()
    results: list[FrameDiff] = []
    if reference.is_dir():
        ref_files, test_files = frame_files(reference), frame_files(test)
        if only is not None:
            ref_files = {k: v for k, v in ref_files.items() if k in only}
            test_files = {k: v for k, v in test_files.items() if k in only}
        if not ref_files and not test_files:
            raise DiffError(f"{reference} and {test}: neither folder holds an .exr frame")
        for key in sorted(set(ref_files) | set(test_files), key=lambda k: (isinstance(k, str), k)):
            number = key if isinstance(key, int) else None
            if key not in test_files:
                results.append(FrameDiff(ref_files[key].name, number, missing=f"missing from {test}"))
            elif key not in ref_files:
                results.append(FrameDiff(test_files[key].name, number, missing=f"missing from {reference}"))
            else:
                result, pictures = compare_frames(ref_files[key], test_files[key], thresholds, number)
                results.append(result)
                if pictures_to is not None:
                    write_pictures(pictures_to, test_files[key].stem, pictures)
    else:
        match = FRAME_NUMBER.search(test.name)
        result, pictures = compare_frames(reference, test, thresholds, int(match.group(1)) if match else None)
        results.append(result)
        if pictures_to is not None:
            write_pictures(pictures_to, test.stem, pictures)
    return DiffReport(tuple(results), thresholds, time.perf_counter() - started)


def display(rgb: np.ndarray) -> np.ndarray:
    """Linear RGB ``(h, w, 3)`` as 8-bit sRGB for a picture (the comparison's view: exposure 0)."""
    linear = ldr_view(rgb)
    encoded = np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * np.power(linear, 1 / 2.4) - 0.055)
    return np.round(encoded * 255).astype(np.uint8)


def heat(error: np.ndarray) -> np.ndarray:
    """A FLIP error map ``(h, w)`` in [0, 1] as an 8-bit RGB heat map (black, red, yellow, white)."""
    e = np.clip(error, 0.0, 1.0)[..., None]
    ramp = np.concatenate([np.clip(3 * e, 0, 1), np.clip(3 * e - 1, 0, 1), np.clip(3 * e - 2, 0, 1)], axis=-1)
    return np.round(ramp * 255).astype(np.uint8)


def write_pictures(folder: Path, stem: str, pictures: dict[str, np.ndarray]) -> list[Path]:
    """``<stem>.error.png`` (the FLIP heat map) and ``<stem>.side.png`` (reference | test | error)."""
    import imageio.v3 as imageio

    from pipeline.atomic import replacing

    folder = Path(folder)
    error = heat(pictures["error"])
    side = np.concatenate([display(pictures["reference"]), display(pictures["test"]), error], axis=1)
    written = []
    for name, image in ((f"{stem}.error.png", error), (f"{stem}.side.png", side)):
        with replacing(folder / name) as temporary:
            imageio.imwrite(temporary, image, extension=".png")
        written.append(folder / name)
    return written


def report_table(report: DiffReport) -> str:
    """The terminal table: one row per frame, failing frames first."""
    rows = [("frame", "verdict", "beauty FLIP", "rel MSE", "crack IoU", "why")]
    for result in sorted(report.frames, key=lambda f: (f.passed, f.frame if f.frame is not None else -1)):
        beauty = result.metrics.get("beauty", {})
        crack = result.metrics.get("crack", {})
        why = result.missing or "; ".join(result.failures)
        rows.append((result.name, "ok" if result.passed else "DIFFERS", f"{beauty['flip']:.4f}" if beauty else "-",
                     f"{beauty['rel_mse']:.5f}" if beauty else "-", f"{crack['iou']:.3f}" if crack else "-", why))
    widths = [max(len(row[k]) for row in rows) for k in range(5)]
    lines = ["  ".join(cell.ljust(width) for cell, width in zip(row[:5], widths)) + ("  " + row[5] if row[5] else "")
             for row in rows]
    summary = report.as_dict()
    lines.append(f"{summary['failed']} of {summary['frames']} frame(s) differ; "
                 f"{summary['frames_per_second']} frames per second")
    return "\n".join(line.rstrip() for line in lines)
