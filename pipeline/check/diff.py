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
each overridable as ``layer.metric=value``): the **absolute** mode, for two plain renders.

Frames that carry their noise (``variance.*`` layers: reference renders, ``crackle reference``)
are judged by the **noise** test instead (:func:`compare_frames`): Monte Carlo renders differ
between seeds, variants and machines by more than any fixed FLIP threshold can allow (FLIP 0.09
between two seeds of the vase at 16 spp, denoised), while the changes that matter can be smaller
(a light 10 % brighter: FLIP 0.025). Numpy, scipy and flip-evaluator only: no renderer.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import CrackleError
from pipeline.render.exr import FRAME_NUMBER, frame_files, read_exr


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
        noise_alpha: the noise test's chance of failing a frame that differs by noise alone
            (family-wise over every block, scale, channel and layer of the frame).
        noise_tolerance, noise_floor: a block mean that differs by less than
            ``noise_tolerance * |value| + noise_floor`` is never a difference, however little
            noise it has (half-float storage, float differences between variants).
    """

    beauty_flip: float = 0.05
    beauty_rel_mse: float = 0.02
    albedo_tolerance: float = 0.05
    normal_tolerance: float = 0.1
    depth_tolerance: float = 0.01
    data_share: float = 0.01
    crack_iou: float = 0.9
    crack_mad: float = 0.02
    noise_alpha: float = 1e-3
    noise_tolerance: float = 0.002
    noise_floor: float = 1e-4

    #: ``layer.metric`` (as printed) -> field.
    NAMES = {
        "beauty.flip": "beauty_flip",
        "beauty.rel_mse": "beauty_rel_mse",
        "albedo.tolerance": "albedo_tolerance",
        "N.tolerance": "normal_tolerance",
        "depth.tolerance": "depth_tolerance",
        "data.share": "data_share",
        "crack.iou": "crack_iou",
        "crack.mad": "crack_mad",
        "noise.alpha": "noise_alpha",
        "noise.tolerance": "noise_tolerance",
        "noise.floor": "noise_floor",
    }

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
            if not (np.isfinite(number) and number >= 0) or (name == "noise.alpha" and not 0 < number < 1):
                raise DiffError(
                    f"--threshold {text!r}: the value must be a number >= 0"
                    + (" and < 1, e.g. noise.alpha=0.0001" if name == "noise.alpha" else f", e.g. {name}=0.05")
                )
            if name == "noise.floor" and number < 1e-12:
                # A pixel without noise is judged by its difference over the floor: 0 would divide by 0.
                raise DiffError(f"--threshold {text!r}: noise.floor must be > 0 (at least 1e-12), e.g. noise.floor=1e-5")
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
    mode: str = "absolute"
    #: What changed, in words, before the statistics (see :func:`change_in_words`).
    words: tuple[str, ...] = ()

    @property
    def passed(self) -> bool:
        return not self.failures and self.missing is None

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "frame": self.frame,
            "passed": self.passed,
            "missing": self.missing,
            "mode": self.mode,
            "summary": list(self.words),
            "failures": list(self.failures),
            "metrics": self.metrics,
        }


@dataclass(frozen=True)
class DiffReport:
    frames: tuple[FrameDiff, ...]
    thresholds: Thresholds
    seconds: float

    @property
    def passed(self) -> bool:
        return all(frame.passed for frame in self.frames)

    def as_dict(self) -> dict[str, Any]:
        """The report as plain JSON types: every non-finite number is None (``json.dumps`` of it never
        writes the NaN literal that JSON lacks)."""
        compared = [f for f in self.frames if f.missing is None]
        return json_safe(
            {
                "passed": self.passed,
                "frames": len(self.frames),
                "failed": sum(not f.passed for f in self.frames),
                "frames_per_second": round(len(compared) / self.seconds, 3) if self.seconds > 0 else None,
                "thresholds": dataclasses.asdict(self.thresholds),
                "results": [f.as_dict() for f in self.frames],
            }
        )


def json_safe(value: Any) -> Any:
    """``value`` with numpy scalars as Python numbers and NaN or infinite floats as None."""
    if isinstance(value, dict):
        return {str(key): json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(item) for item in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    return value


def _channels(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    try:
        return read_exr(path)
    except Exception as error:  # OpenEXR raises plain exceptions for unreadable files
        raise DiffError(f"{path}: cannot read it as an EXR frame ({error}); give crackle render output") from None


def finite_channels(
    reference: dict[str, np.ndarray], test: dict[str, np.ndarray]
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, dict[str, int]]]:
    """Both frames' channels with every NaN or infinite value as 0 (and every negative variance
    as 0), and what was found, by channel.

    Comparisons with NaN are false: without this, one NaN pixel made a FLIP, an MSE or the noise
    test's maximum pass a frame that differs everywhere. The counts (only channels with something
    to report) are ``reference`` and ``test`` (values that are not finite, or negative variances)
    and ``mismatched`` (pixels where one side is a number and the other is not, or the two are
    different kinds of non-number): each of those is a difference.
    """
    clean_reference, clean_test = dict(reference), dict(test)
    report: dict[str, dict[str, int]] = {}
    for name in sorted(set(reference) | set(test)):
        masks = []
        for channels, clean in ((reference, clean_reference), (test, clean_test)):
            if name not in channels:
                masks.append(None)
                continue
            values = np.asarray(channels[name])
            bad = ~np.isfinite(values)
            if name.startswith("variance."):
                bad |= values < 0
            if bad.any():
                clean[name] = np.where(bad, 0, values).astype(values.dtype)
            masks.append(bad)
        counts = {side: int(mask.sum()) for side, mask in zip(("reference", "test"), masks) if mask is not None and mask.any()}
        if masks[0] is not None and masks[1] is not None and masks[0].shape == masks[1].shape and counts:
            # NaN 0, -inf -1, +inf +1 (and a negative variance -1): two bad values of different kinds differ.
            kind = [np.nan_to_num(np.sign(np.asarray(c[name], dtype=np.float64)), nan=0.0) for c in (reference, test)]
            mismatched = (masks[0] != masks[1]) | (masks[0] & masks[1] & (kind[0] != kind[1]))
            if mismatched.any():
                counts["mismatched"] = int(mismatched.sum())
        if counts:
            report[name] = counts
    return clean_reference, clean_test, report


def invalid_failures(invalid: dict[str, dict[str, int]], reference_path: Path, test_path: Path) -> list[str]:
    """The failures :func:`finite_channels`' counts make: a value that is a number on one side and
    not on the other, and any damaged variance (its noise estimate cannot be trusted)."""
    failures = []
    for name, counts in invalid.items():
        if name.startswith("variance."):
            for side, path in (("reference", reference_path), ("test", test_path)):
                if counts.get(side):
                    failures.append(
                        f"{name}: {counts[side]} value(s) of {path.name} are negative, NaN or infinite: its "
                        "noise estimate is damaged (render or bless it again)"
                    )
        elif counts.get("mismatched"):
            failures.append(
                f"{name}: {counts['mismatched']} pixel(s) are NaN or infinite on one side and not on the other "
                f"(test {counts.get('test', 0)}, reference {counts.get('reference', 0)} non-finite)"
            )
    return failures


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

    error_map, mean, _ = flip_evaluator.evaluate(ldr_view(reference), ldr_view(test), "LDR", inputsRGB=False, applyMagma=False)
    return float(mean), np.asarray(error_map, dtype=np.float32).reshape(reference.shape[:2])


DATA_LAYERS = {
    "albedo": (("albedo.R", "albedo.G", "albedo.B"), "albedo_tolerance"),
    "N": (("N.X", "N.Y", "N.Z"), "normal_tolerance"),
    "depth": (("depth.Z",), "depth_tolerance"),
}

#: Layer -> its channels, in the order the noise test reports them.
NOISE_TESTED = {"beauty": ("R", "G", "B"), "albedo": ("R", "G", "B"), "N": ("X", "Y", "Z"), "depth": ("Z",), "crack": ("Y",)}
#: The noise test's statistics, each over blocks of a size (pixels; 0: the whole frame):
#: ``mean``: Stouffer's sum of the pixels' t, a shift (a crack moved by a pixel or two shows in 4 x 4
#: blocks); ``sign``: more pixels up than down, beyond chance (robust to fireflies: it catches a
#: light 10 % brighter, whose shift is below a frame's noise but has one sign everywhere);
#: ``spread``: the t's spread beyond noise, one-sided (a sub-pixel camera turn moves every edge and
#: texture detail a little, in no one direction).
NOISE_STATISTICS: tuple[tuple[str, int], ...] = (
    ("mean", 4),
    ("mean", 16),
    ("mean", 0),
    ("sign", 16),
    ("sign", 0),
    ("spread", 16),
    ("spread", 0),
)


@dataclass(frozen=True)
class NoiseTest:
    """The noise test of one layer: the worst statistic, as ``score`` = |Z| / its limit (1: the edge).

    Attributes:
        score: largest |Z| / limit over the layer's statistics, blocks and channels (> 1: differs).
        statistic: which (a name of :data:`NOISE_STATISTICS`).
        channel, block, x, y: where: the channel, the block size (0: whole frame), the block's
            top-left pixel.
        z, limit: that block's statistic and the Bonferroni-corrected normal quantile.
        tests: how many statistics x blocks x channels this layer tested.
        significance: ``(h, w)`` float32, per pixel the score of its 4-pixel block's ``mean``
            (max over channels): where the picture moved beyond noise.
    """

    score: float
    statistic: str
    channel: str
    block: int
    x: int
    y: int
    z: float
    limit: float
    tests: int
    significance: np.ndarray = field(repr=False, compare=False)

    def as_dict(self) -> dict[str, Any]:
        return {
            "score": round(self.score, 4),
            "statistic": self.statistic,
            "channel": self.channel,
            "block": self.block,
            "x": self.x,
            "y": self.y,
            "z": round(self.z, 3),
            "limit": round(self.limit, 3),
            "tests": self.tests,
        }


def _block_sums(values: np.ndarray, block: int) -> np.ndarray:
    """Sums of ``(h, w, c)`` over ``block`` x ``block`` tiles (partial tiles at the edges): ``(H, W, c)``.
    ``block`` 0: the whole frame, ``(1, 1, c)``."""
    h, w = values.shape[:2]
    if block == 0:
        return values.sum(axis=(0, 1), keepdims=True)
    padded = np.zeros((-(-h // block) * block, -(-w // block) * block, values.shape[2]), dtype=np.float64)
    padded[:h, :w] = values
    rows, cols = padded.shape[0] // block, padded.shape[1] // block
    return padded.reshape(rows, block, cols, block, -1).sum(axis=(1, 3))


def pixel_statistics(
    reference: np.ndarray,
    test: np.ndarray,
    reference_variance: np.ndarray,
    test_variance: np.ndarray | None,
    reference_dof: float,
    test_dof: float,
    thresholds: Thresholds,
) -> tuple[np.ndarray, np.ndarray]:
    """Each pixel's Welch t of ``test - reference``, and its variance under noise alone.

    The difference first loses the tolerance (``noise.tolerance * |value| + noise.floor``, a dead
    zone: a difference inside it counts as none), then is divided by its noise and the tolerance
    together (``sqrt(var_ref + var_test + tolerance^2)``), so that a pixel without noise (the sky,
    an empty depth) that changes beyond the tolerance still counts, finitely.

    Args:
        reference, test: ``(h, w, c)`` the layer's values.
        reference_variance, test_variance: ``(h, w, c)`` variance of each pixel's mean (None: the
            test's noise is taken to be the reference's: same settings).
        reference_dof, test_dof: the degrees of freedom of the variance estimates (spp - 1).

    Returns:
        ``t`` and ``var_t``, each ``(h, w, c)`` float64: ``var_t`` is the Student-t variance
        ``nu / (nu - 2)`` at the pixel's Satterthwaite degrees of freedom, times the share of
        its denominator that is noise (0 for a pixel without noise).
    """
    if test_variance is None:
        test_variance, test_dof = reference_variance, reference_dof
    reference_variance = reference_variance.astype(np.float64)
    test_variance = test_variance.astype(np.float64)
    difference = (test - reference).astype(np.float64)
    tolerance = thresholds.noise_tolerance * np.maximum(np.abs(reference), np.abs(test)) + thresholds.noise_floor
    excess = np.sign(difference) * np.maximum(np.abs(difference) - tolerance, 0.0)
    noise = reference_variance + test_variance
    t = excess / np.sqrt(noise + tolerance**2)
    with np.errstate(divide="ignore", invalid="ignore"):
        spread = reference_variance**2 / max(reference_dof, 1.0) + test_variance**2 / max(test_dof, 1.0)
        dof = np.where(spread > 0, noise**2 / spread, np.inf)
        student = np.where(dof > 2.5, dof / (dof - 2.0), 5.0)  # nu <= 2.5 (one noisy side, few samples): capped
        var_t = np.where(noise > 0, student * noise / (noise + tolerance**2), 0.0)
    return t, var_t


def noise_tests(
    t: np.ndarray, var_t: np.ndarray, alpha: float, count: int
) -> list[tuple[str, int, np.ndarray, np.ndarray, float]]:
    """The blocks' statistics of :data:`NOISE_STATISTICS`: ``(statistic, block, score, Z, limit)``.

    Each Z is about standard normal under noise alone (conservative: the variance estimates err
    high), ``+ 1`` in a denominator keeps a block without noise finite:

    * ``mean``: ``sum(t) / sqrt(sum(var_t) + 1)``;
    * ``sign``: ``(ups - downs) / sqrt(ups + downs + 1)``, pixels in the dead zone left out (a
      sign test: under noise alone a pixel is as likely up as down, whatever its distribution);
    * ``spread``: ``(sum(t^2) - sum(var_t)) / sqrt(2 sum(var_t^2) + 1)``, one-sided.

    The limit is the normal quantile at ``alpha / count`` (two-sided for ``mean`` and ``sign``):
    Bonferroni over the frame's ``count`` tests; ``score = |Z| / limit`` (``spread``: Z / limit).
    The arrays are ``(H, W, c)``.
    """
    from scipy import stats

    share = alpha / max(count, 1)
    two_sided, one_sided = float(stats.norm.isf(share / 2)), float(stats.norm.isf(share))
    signs = np.sign(t)
    results = []
    for statistic, block in NOISE_STATISTICS:
        if statistic == "mean":
            z = _block_sums(t, block) / np.sqrt(_block_sums(var_t, block) + 1.0)
            results.append((statistic, block, np.abs(z) / two_sided, z, two_sided))
        elif statistic == "sign":
            z = _block_sums(signs, block) / np.sqrt(_block_sums(np.abs(signs), block) + 1.0)
            results.append((statistic, block, np.abs(z) / two_sided, z, two_sided))
        else:
            z = (_block_sums(t**2, block) - _block_sums(var_t, block)) / np.sqrt(2.0 * _block_sums(var_t**2, block) + 1.0)
            results.append((statistic, block, np.maximum(z, 0.0) / one_sided, z, one_sided))
    return results


def _noise_test(t: np.ndarray, var_t: np.ndarray, alpha: float, count: int, channels: tuple[str, ...]) -> NoiseTest:
    h, w = t.shape[:2]
    worst: NoiseTest | None = None
    significance = np.zeros((h, w), dtype=np.float32)
    tests = 0
    for statistic, block, score, z, limit in noise_tests(t, var_t, alpha, count):
        score = np.nan_to_num(score, nan=np.inf)  # a statistic that is not a number fails, never passes unseen
        tests += score.size
        y, x, c = np.unravel_index(int(np.argmax(score)), score.shape)
        if worst is None or score[y, x, c] > worst.score:
            size = block or max(h, w)
            worst = NoiseTest(
                float(score[y, x, c]),
                statistic,
                channels[c],
                block,
                int(x * size),
                int(y * size),
                float(z[y, x, c]),
                limit,
                0,
                significance,
            )
        if (statistic, block) == NOISE_STATISTICS[0]:
            tiles = score.max(axis=-1).repeat(block, axis=0).repeat(block, axis=1)
            significance[:] = tiles[:h, :w]
    return dataclasses.replace(worst, tests=tests)


def noise_test_count(shape: tuple[int, int], channels: int) -> int:
    """How many block tests :func:`noise_tests` makes on a ``(h, w)`` layer of ``channels`` channels."""
    h, w = shape
    return channels * sum(1 if b == 0 else -(-h // b) * -(-w // b) for _, b in NOISE_STATISTICS)


def _variance(channels: dict[str, np.ndarray], layer: str, names: tuple[str, ...]) -> np.ndarray | None:
    from pipeline.layers import VARIANCE_OF

    prefix = VARIANCE_OF[layer]
    return _layer(channels, tuple(f"{prefix}.{name}" for name in names))


def compare_frames(
    reference_path: Path, test_path: Path, thresholds: Thresholds = Thresholds(), frame: int | None = None
) -> tuple[FrameDiff, dict[str, np.ndarray]]:
    """Compare one test frame with its reference.

    Two modes, by what the files carry:

    * **noise** (the reference, or the test, has ``variance.*`` layers: a reference render):
      per layer the noise test of :func:`noise_tests` on the unbiased estimates (the beauty's raw
      render: ``noisy`` when denoised), failing when any block mean differs beyond its noise at
      family-wise chance ``noise.alpha``. FLIP, relative MSE, shares off and IoU are measured
      and shown, not judged: between two seeds they measure noise (FLIP 0.09 on the vase at 16
      spp, denoised), not change.
    * **absolute** (neither has them: two plain renders): the fixed thresholds of :class:`Thresholds`.

    Returns:
        The frame's result, and pictures for ``-o``: ``reference``, ``test`` (linear RGB),
        ``error`` (the FLIP map) and, in noise mode, ``significance`` (noise score per pixel), each
        ``(h, w[, 3])`` float32.

    Raises:
        DiffError: a file cannot be read, the sizes differ, or the test lacks a layer the reference has.
    """
    (reference, reference_header), (test, test_header) = _channels(reference_path), _channels(test_path)
    reference, test, invalid = finite_channels(reference, test)
    ref_rgb, test_rgb = _layer(reference, ("R", "G", "B")), _layer(test, ("R", "G", "B"))
    for path, rgb in ((reference_path, ref_rgb), (test_path, test_rgb)):
        if rgb is None:
            raise DiffError(f"{path}: has no beauty layer (channels R, G, B)")
    if ref_rgb.shape != test_rgb.shape:
        raise DiffError(
            f"{test_path}: is {test_rgb.shape[1]} x {test_rgb.shape[0]} pixels but its reference "
            f"{reference_path} is {ref_rgb.shape[1]} x {ref_rgb.shape[0]}: render at the reference's resolution"
        )
    noise_mode = (
        _variance(reference, "beauty", NOISE_TESTED["beauty"]) is not None
        or _variance(test, "beauty", NOISE_TESTED["beauty"]) is not None
    )
    metrics: dict[str, dict[str, float]] = {}
    failures: list[str] = []
    judged: list[str] = []  # absolute-mode failures, judged only in that mode
    if invalid:
        metrics["invalid"] = {name: dict(counts) for name, counts in invalid.items()}
        failures += invalid_failures(invalid, reference_path, test_path)

    flip, error_map = flip_map(ref_rgb, test_rgb)
    rel_mse = float(np.mean((test_rgb - ref_rgb) ** 2 / (ref_rgb**2 + 0.01)))
    metrics["beauty"] = {"flip": round(flip, 5), "rel_mse": round(rel_mse, 6)}
    if flip > thresholds.beauty_flip:
        judged.append(f"beauty.flip {flip:.4f} > {thresholds.beauty_flip}")
    if rel_mse > thresholds.beauty_rel_mse:
        judged.append(f"beauty.rel_mse {rel_mse:.5f} > {thresholds.beauty_rel_mse}")
    # The crack first: when its mask moved, that is the change; the data layers follow from it.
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
            judged.append(f"crack.iou {iou:.3f} < {thresholds.crack_iou}")
        if mad > thresholds.crack_mad:
            judged.append(f"crack.mad {mad:.4f} > {thresholds.crack_mad}")
    for layer, (names, tolerance_field) in DATA_LAYERS.items():
        ref_layer, test_layer = _layer(reference, names), _layer(test, names)
        if ref_layer is None:
            continue
        if test_layer is None:
            raise DiffError(
                f"{test_path}: has no {layer} layer ({', '.join(names)}) but its reference {reference_path} "
                "has: render with the reference's render.aovs"
            )
        error = np.abs(test_layer - ref_layer).max(axis=-1)
        tolerance = getattr(thresholds, tolerance_field)
        limit = tolerance * np.maximum(np.abs(ref_layer[..., 0]), 1e-6) if layer == "depth" else tolerance
        share = float(np.mean(error > limit))
        metrics[layer] = {
            "mean_abs": round(float(error.mean()), 6),
            "max_abs": round(float(error.max()), 6),
            "share_off": round(share, 6),
        }
        if share > thresholds.data_share:
            judged.append(f"{layer}.share_off {share:.4f} > {thresholds.data_share} (pixels off by more than {tolerance})")
    pictures = {"reference": ref_rgb, "test": test_rgb, "error": error_map}
    if not noise_mode:
        words = change_in_words(ref_rgb, test_rgb, error_map > VISIBLE_FLIP, ref_crack, test_crack, metrics)
        return FrameDiff(test_path.name, frame, metrics, tuple(failures + judged), mode="absolute", words=tuple(words)), pictures

    # The noise test: on the raw render (what the denoiser was given), and the data layers.
    dofs = [max(float(header.get("spp", 2)) - 1.0, 1.0) for header in (reference_header, test_header)]
    tested: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for layer, names in NOISE_TESTED.items():
        prefix = ("noisy." if "noisy.R" in reference else "") if layer == "beauty" else f"{layer}."
        test_prefix = ("noisy." if "noisy.R" in test else "") if layer == "beauty" else f"{layer}."
        ref_values = _layer(reference, tuple(prefix + n for n in names))
        test_values = _layer(test, tuple(test_prefix + n for n in names))
        ref_variance, test_variance = _variance(reference, layer, names), _variance(test, layer, names)
        if ref_values is None or test_values is None or (ref_variance is None and test_variance is None):
            continue
        ref_dof, test_dof = dofs
        if ref_variance is None:  # only the test knows its noise: the reference is taken to have the same
            ref_variance, test_variance, ref_dof = test_variance, None, test_dof
        tested[layer] = pixel_statistics(ref_values, test_values, ref_variance, test_variance, ref_dof, test_dof, thresholds)
    count = sum(noise_test_count(ref_rgb.shape[:2], len(NOISE_TESTED[layer])) for layer in tested)
    significance = np.zeros(ref_rgb.shape[:2], dtype=np.float32)
    worst: tuple[float, str] = (0.0, "")
    for layer, (t, var_t) in tested.items():
        result = _noise_test(t, var_t, thresholds.noise_alpha, count, NOISE_TESTED[layer])
        metrics.setdefault(layer, {})["noise_score"] = round(result.score, 4)
        metrics.setdefault("noise", {})[layer] = result.as_dict()
        significance = np.maximum(significance, result.significance)
        if result.score > worst[0]:
            worst = (result.score, layer)
        if result.score > 1.0:
            scale = f"{result.block} x {result.block} block at pixel ({result.x}, {result.y})" if result.block else "whole frame"
            failures.append(
                f"{layer}.{result.channel} differs beyond noise ({result.statistic}) over the {scale}: "
                f"|Z| {abs(result.z):.1f} > {result.limit:.1f} (score {result.score:.2f})"
            )
    metrics.setdefault("noise", {})["score"] = round(worst[0], 4)
    pictures["significance"] = significance
    # Between two renders only what lies beyond the noise is a change: the FLIP map shows noise too.
    words = change_in_words(
        ref_rgb,
        test_rgb,
        significance > 1.0,
        ref_crack,
        test_crack,
        metrics,
        within_noise=metrics.get("beauty", {}).get("noise_score", 0.0) <= 1.0,
    )
    return FrameDiff(test_path.name, frame, metrics, tuple(failures), mode="noise", words=tuple(words)), pictures


#: Mean FLIP of a pixel above which a person sees the change (FLIP's own reading: 0 identical, 1 most different).
VISIBLE_FLIP = 0.2
#: Fewest pixels in or out of the crack mask on one side only that the words call a change.
MIN_CRACK_CHANGE = 4


def change_in_words(
    reference: np.ndarray,
    test: np.ndarray,
    changed: np.ndarray,
    ref_crack: np.ndarray | None,
    test_crack: np.ndarray | None,
    metrics: dict[str, dict[str, float]],
    within_noise: bool | None = None,
) -> list[str]:
    """What changed between two frames, in sentences a person reads before the statistics:
    brightness over the whole frame, where the picture changed, the crack mask, the data layers.

    Args:
        reference, test: ``(h, w, 3)`` linear RGB.
        changed: ``(h, w)`` bool, pixels that changed (visibly, or beyond the noise).
        ref_crack, test_crack: ``(h, w, 1)`` crack masks, or None.
        metrics: the frame's metrics (data layers' ``share_off``).
        within_noise: whether the brightness change lies within the beauty's noise (None: not known).
    """
    words = []
    weights = np.array([0.2126, 0.7152, 0.0722], dtype=np.float64)
    before, after = float(np.mean(reference @ weights)), float(np.mean(test @ weights))
    if before > 0:
        change = after / before - 1.0
        noise = " (within the noise)" if within_noise else ""
        words.append(
            f"about {100 * abs(change):.1f} % {'brighter' if change > 0 else 'darker'} over the whole frame{noise}"
            if abs(change) >= 5e-4
            else "the same brightness over the whole frame (within 0.05 %)"
        )
    share = float(np.mean(changed))
    if share > 0:
        rows, columns = np.nonzero(changed)
        words.append(
            f"changed over {_percent(share)} % of the frame, within x {columns.min()}-{columns.max()}, "
            f"y {rows.min()}-{rows.max()}"
        )
    else:
        words.append("no pixel changed" + (" beyond the noise" if within_noise is not None else " visibly"))
    if ref_crack is not None and test_crack is not None:
        a, b = ref_crack[..., 0] > 0.5, test_crack[..., 0] > 0.5
        count_a, count_b = int(a.sum()), int(b.sum())
        iou = metrics.get("crack", {}).get("iou", 1.0)
        if int(np.count_nonzero(a ^ b)) < MIN_CRACK_CHANGE:
            pass  # a pixel or two at the mask's edge: nothing a person would call a change
        elif count_a == 0 and count_b:
            words.append(f"a crack appeared ({count_b} pixels) where the reference has none")
        elif count_b == 0 and count_a:
            words.append(f"the crack is gone (the reference shows {count_a} crack pixels)")
        elif count_a and iou < 0.999:
            grown = count_b / count_a - 1.0
            shift = float(np.linalg.norm(np.argwhere(b).mean(axis=0) - np.argwhere(a).mean(axis=0)))
            if abs(grown) > 0.05 and shift < 2.0:
                words.append(
                    f"the crack {'grew' if grown > 0 else 'shrank'} by {100 * abs(grown):.0f} % of its pixels (IoU {iou:.2f})"
                )
            else:
                words.append(f"the crack mask moved: IoU {iou:.2f}, its centre by {shift:.1f} pixels")
    for layer in DATA_LAYERS:
        off = metrics.get(layer, {}).get("share_off", 0.0)
        if off > 0:
            words.append(f"{layer} differs at {_percent(off)} % of the pixels")
    return words


def _percent(share: float) -> str:
    """A share as a percentage a person reads: ``100``, ``4``, ``0.61``."""
    value = 100 * share
    return f"{value:.0f}" if value >= 10 else f"{value:.2g}"


def diff(
    reference: Path,
    test: Path,
    thresholds: Thresholds = Thresholds(),
    pictures_to: Path | None = None,
    only: range | None = None,
    report_to: Path | None = None,
    report_context: dict[str, Any] | None = None,
    report_title: str | None = None,
) -> DiffReport:
    """Compare two frames or two folders of frames (see the module docstring).

    Args:
        pictures_to: write each frame's heat map and reference | test | error picture here.
        only: compare only these frame numbers of two folders (None: every frame on either side).
        report_to: write the HTML report (:mod:`pipeline.check.report`) here, ``index.html``.
        report_context, report_title: extra summary lines for the report (name -> value), its heading.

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
    images: dict[str, dict[str, bytes]] = {}

    def keep(result: FrameDiff, pictures: dict[str, np.ndarray], stem: str) -> None:
        results.append(result)
        if pictures_to is not None:
            write_pictures(pictures_to, stem, pictures)
        if report_to is not None:
            from pipeline.check.report import frame_pictures

            images[result.name] = frame_pictures(pictures)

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
                keep(result, pictures, test_files[key].stem)
    else:
        match = FRAME_NUMBER.search(test.name)
        result, pictures = compare_frames(reference, test, thresholds, int(match.group(1)) if match else None)
        keep(result, pictures, test.stem)
    report = DiffReport(tuple(results), thresholds, time.perf_counter() - started)
    if report_to is not None:
        from pipeline.check.report import write_report

        write_report(Path(report_to), report, images, report_title or f"crackle diff: {test} against {reference}", report_context)
    return report


def display(rgb: np.ndarray) -> np.ndarray:
    """Linear RGB ``(h, w, 3)`` as 8-bit sRGB for a picture (the comparison's view: exposure 0)."""
    from pipeline.preview import srgb_encode, to_8bit

    return to_8bit(srgb_encode(ldr_view(rgb)))


def heat(error: np.ndarray) -> np.ndarray:
    """A FLIP error map ``(h, w)`` in [0, 1] as an 8-bit RGB heat map (black, red, yellow, white)."""
    e = np.clip(error, 0.0, 1.0)[..., None]
    ramp = np.concatenate([np.clip(3 * e, 0, 1), np.clip(3 * e - 1, 0, 1), np.clip(3 * e - 2, 0, 1)], axis=-1)
    return np.round(ramp * 255).astype(np.uint8)


def write_pictures(folder: Path, stem: str, pictures: dict[str, np.ndarray]) -> list[Path]:
    """``<stem>.error.png`` (the FLIP heat map) and ``<stem>.side.png`` (reference | test | error, and
    the noise significance when the frames carry their noise)."""
    import imageio.v3 as imageio

    from pipeline.atomic import replacing

    folder = Path(folder)
    error = heat(pictures["error"])
    panels = [display(pictures["reference"]), display(pictures["test"]), error]
    if "significance" in pictures:
        panels.append(heat(pictures["significance"]))
    side = np.concatenate(panels, axis=1)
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
        why = result.missing or "; ".join(result.words[:3] if result.passed else list(result.words) + list(result.failures))
        rows.append(
            (
                result.name,
                "ok" if result.passed else "DIFFERS",
                f"{beauty['flip']:.4f}" if beauty else "-",
                f"{beauty['rel_mse']:.5f}" if beauty else "-",
                f"{crack['iou']:.3f}" if crack else "-",
                why,
            )
        )
    widths = [max(len(row[k]) for row in rows) for k in range(5)]
    lines = [
        "  ".join(cell.ljust(width) for cell, width in zip(row[:5], widths)) + ("  " + row[5] if row[5] else "") for row in rows
    ]
    summary = report.as_dict()
    lines.append(f"{summary['failed']} of {summary['frames']} frame(s) differ; {summary['frames_per_second']} frames per second")
    return "\n".join(line.rstrip() for line in lines)
