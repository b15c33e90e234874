"""Benchmark: image quality at equal time (issue 8). Prints one JSON line per setting and a summary.

    .venv/bin/python tests/bench/bench_quality.py [scene.toml:frame ...] [--reference-spp N] [--quick]
        [--modes "independent;multijitter+oidn(chain,high)"]

For each scene frame (default: icefield frame 12 and the vase's still) a reference is rendered
once (two independent renders of ``--reference-spp`` samples each, 1024 by default, averaged;
cached under renders/bench/). Then every setting below is rendered with another seed and
compared with it:

* ``independent`` without the denoiser and without the clamp (crackle before issue 8), and with
  the clamp, at 16 ... 256 spp, and on by doubling (up to 1024) until it reaches the target;
* ``multijitter`` without the denoiser at 16 ... 256 spp (also extended);
* ``multijitter`` with the denoiser at 4 ... 64 spp, with each normal variant for the guide.

The ``spp`` column is the count the sampler took (multijitter rounds 32 up to 35).

Per setting: seconds (render plus denoise, the kernel compiled beforehand), RMSE, mean LDR-FLIP
of the clamped linear image (the reference's fixed view: exposure 0), fireflies (pixels with a
FLIP error above 0.5), the crack contrast kept (crack-mask region against a ring around it,
relative to the reference's) and the mean brightness against the reference's (bias). The summary
gives, per mode, the time to reach FLIP 0.04 (interpolated in log time between the settings that
bracket it) and the ratio of the new default's to the old one's.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
sys.path.insert(0, str(REPO))

TARGET_FLIP = 0.04
#: The most samples a baseline without a denoiser is extended to while it has not reached the target.
EXTEND_LIMIT = 1024
#: The auxiliary normal the renderer uses by default (see pipeline.render.mitsuba_backend).
DEFAULT_NORMAL = "chain"


def _scene_with(scene, **render):
    return dataclasses.replace(scene, render=dataclasses.replace(scene.render, **render))


def flip_ldr(reference: np.ndarray, test: np.ndarray) -> tuple[float, np.ndarray]:
    import flip_evaluator

    error_map, mean, _ = flip_evaluator.evaluate(
        np.clip(reference, 0, 1).astype(np.float32),
        np.clip(test, 0, 1).astype(np.float32),
        "LDR",
        inputsRGB=False,
        applyMagma=False,
    )
    return float(mean), np.asarray(error_map).reshape(reference.shape[:2])


def crack_contrast(image: np.ndarray, mask: np.ndarray) -> float:
    """Mean luminance in the crack region minus that of a ring around it (absolute)."""
    from scipy import ndimage

    region = mask > 0.5
    if region.sum() == 0:
        return 0.0
    ring = ndimage.binary_dilation(region, iterations=3) & ~region
    luminance = image[..., :3] @ np.array([0.2126, 0.7152, 0.0722])
    return float(abs(luminance[region].mean() - luminance[ring].mean()))


def render_frame(
    scene,
    frame: int,
    layers: tuple[str, ...],
    variant: str,
    seed: int,
    denoised: bool,
    normal_mode: str = "chain",
    timed: bool = True,
) -> tuple[np.ndarray, dict, float, int]:
    """``(h, w, 3)`` image (denoised when asked), its layers, seconds (render + denoise) and the
    sample count the sampler really took (multijitter rounds 32 up to 35).

    ``timed=False`` (references) renders once, without the untimed warm-up render."""
    from pipeline.render.denoise import denoise
    from pipeline.render.mitsuba_backend import MitsubaRenderer
    from pipeline.stages.frames import frame_geometry, prepare

    prepared = prepare(scene)
    objects = frame_geometry(prepared, scene.frame_time(frame))
    renderer = MitsubaRenderer(scene, layers, variant, normal_mode=normal_mode)
    if not timed:
        rendered = renderer.render(objects, scene.frame_time(frame), seed)
        renderer.close()
        return rendered.beauty[..., :3], rendered.layers, rendered.seconds, renderer.spp
    warm = renderer.render(objects, scene.frame_time(frame), seed + 1000)  # compile the kernels first: not timed
    if denoised:  # and load the denoiser's network
        denoise(warm.beauty[..., :3], warm.layers["albedo"], warm.layers["N"], scene.render.denoise_quality)
    timings = []
    while len(timings) < 3:
        # Timings here are noisy: the shortest of three runs (one run once it takes seconds).
        began = time.perf_counter()
        rendered = renderer.render(objects, scene.frame_time(frame), seed)
        image = rendered.beauty[..., :3]
        if denoised:
            image = denoise(image, rendered.layers["albedo"], rendered.layers["N"], scene.render.denoise_quality)
        timings.append(time.perf_counter() - began)
        if timings[-1] > 4.0:
            break
    seconds = min(timings)
    renderer.close()
    return image, rendered.layers, seconds, renderer.spp


def reference(scene, frame: int, variant: str, spp: int) -> tuple[np.ndarray, np.ndarray]:
    """The reference image and crack mask, cached by the scene's content and settings."""
    from pipeline.render.exr import read_exr, write_exr

    # The code that makes the image is part of the key: a cached reference of older geometry (the
    # growing crack of a frame changed in issue 10) would make every setting look worse.
    code = hashlib.sha256(b"".join(p.read_bytes() for p in sorted((REPO / "pipeline").rglob("*.py")))).hexdigest()[:12]
    key = hashlib.sha256(f"{scene.digest}:{frame}:{variant}:{spp}:{scene.render.resolution}:{code}".encode()).hexdigest()[:12]
    path = REPO / "renders" / "bench" / f"reference-{scene.name}-{frame}-{key}.exr"
    if path.exists():
        channels, _ = read_exr(path)
        image = np.stack([channels[c] for c in "RGB"], -1).astype(np.float32)
        return image, channels["crack.Y"].astype(np.float32)
    # multijitter: unbiased (the benchmark's brightness column checks it) and less noisy than
    # independent at equal samples, so the reference's own noise floor is lower.
    independent = _scene_with(scene, sampler="multijitter", spp=spp, denoise=False)
    first, layers, _, _ = render_frame(independent, frame, ("crack",), variant, 1, False, timed=False)
    second, layers2, _, _ = render_frame(independent, frame, ("crack",), variant, 2, False, timed=False)
    image = 0.5 * (first + second)
    mask = 0.5 * (layers["crack"] + layers2["crack"])[..., 0]
    write_exr(
        path,
        {"beauty": np.concatenate([image, np.ones(image.shape[:2] + (1,), np.float32)], -1), "crack": mask[..., None]},
        {"referenceSpp": 2 * spp},
    )
    return image, mask


def time_to_target(rows: list[dict]) -> float | None:
    """Seconds to reach :data:`TARGET_FLIP`, interpolated in log time between bracketing settings."""
    rows = sorted(rows, key=lambda r: r["seconds"])
    for before, after in zip(rows, rows[1:]):
        if before["flip"] > TARGET_FLIP >= after["flip"]:
            s = (before["flip"] - TARGET_FLIP) / (before["flip"] - after["flip"])
            return float(np.exp(np.log(before["seconds"]) + s * (np.log(after["seconds"]) - np.log(before["seconds"]))))
    if rows and rows[0]["flip"] <= TARGET_FLIP:
        return rows[0]["seconds"]
    return None


def main(targets: list[tuple[Path, int]], reference_spp: int, quick: bool, modes: set[str] | None = None) -> None:
    from pipeline.render.variants import choose_variant
    from pipeline.scene.loader import load_scene

    summary = {}
    for scene_path, frame in targets:
        scene = load_scene(scene_path)
        variant = choose_variant(scene.render.variant)
        ref_image, ref_mask = reference(scene, frame, variant, reference_spp)
        ref_contrast = crack_contrast(ref_image, ref_mask)
        ref_mean = float(ref_image.mean())
        counts = (16, 64, 256) if quick else (16, 32, 64, 128, 256)
        denoised_counts = (4, 16) if quick else (4, 8, 16, 24, 32, 64)
        # (label, sampler, denoised, normal, quality, clamp, counts); the samplers without a
        # denoiser go on doubling past the last count until they reach the target (up to
        # EXTEND_LIMIT): "today's" time is then measured, not extrapolated.
        modes_run = [
            ("independent,no-clamp", "independent", False, "chain", "high", 0.0, counts),
            ("independent", "independent", False, "chain", "high", scene.render.clamp, counts),
            ("multijitter", "multijitter", False, "chain", "high", scene.render.clamp, counts),
        ]
        for quality in ("high", "fast"):
            for mode in ("chain", "first"):
                modes_run.append(
                    (
                        f"multijitter+oidn({mode},{quality})",
                        "multijitter",
                        True,
                        mode,
                        quality,
                        scene.render.clamp,
                        denoised_counts,
                    )
                )
        if modes:
            modes_run = [setting for setting in modes_run if setting[0] in modes]
        rows = []
        for label, sampler, denoised, normal_mode, quality, clamp, mode_counts in modes_run:
            mode_counts = list(mode_counts)
            while mode_counts:
                spp = mode_counts.pop(0)
                test_scene = _scene_with(scene, sampler=sampler, spp=spp, denoise=denoised, denoise_quality=quality, clamp=clamp)
                layers = ("albedo", "N") if denoised else ()
                image, _, seconds, taken = render_frame(test_scene, frame, layers, variant, 7, denoised, normal_mode)
                flip, error_map = flip_ldr(ref_image, image)
                row = {
                    "scene": scene.name,
                    "frame": frame,
                    "mode": label,
                    "spp": taken,
                    "seconds": round(seconds, 3),
                    "flip": round(flip, 4),
                    "rmse": round(float(np.sqrt(np.mean((image - ref_image) ** 2))), 5),
                    "fireflies": int(np.sum(error_map > 0.5)),
                    "crack_contrast_kept": round(crack_contrast(image, ref_mask) / ref_contrast, 3) if ref_contrast else None,
                    "brightness_vs_reference": round(float(image.mean()) / ref_mean, 4),
                }
                rows.append(row)
                print(json.dumps(row), flush=True)
                if not mode_counts and not denoised and flip > TARGET_FLIP and 2 * spp <= EXTEND_LIMIT:
                    mode_counts.append(2 * spp)
        by_mode: dict[str, list[dict]] = {}
        for row in rows:
            by_mode.setdefault(row["mode"], []).append(row)
        reach = {mode: time_to_target(mode_rows) for mode, mode_rows in by_mode.items()}
        old = reach.get("independent,no-clamp") or reach.get("independent")
        new = reach.get(f"multijitter+oidn({DEFAULT_NORMAL},{scene.render.denoise_quality})")
        summary[scene.name] = {
            "seconds_to_flip_0.04": {k: (round(v, 3) if v else None) for k, v in reach.items()},
            "new_over_old": round(new / old, 4) if old and new else None,
        }
    print(json.dumps({"benchmark": "quality", "target_flip": TARGET_FLIP, "summary": summary}))


if __name__ == "__main__":
    arguments = sys.argv[1:]
    spp = 1024
    if "--reference-spp" in arguments:
        k = arguments.index("--reference-spp")
        spp = int(arguments[k + 1])
        del arguments[k : k + 2]
    quick = "--quick" in arguments
    arguments = [a for a in arguments if a != "--quick"]
    modes = None
    if "--modes" in arguments:
        k = arguments.index("--modes")
        modes = set(arguments[k + 1].split(";"))
        del arguments[k : k + 2]
    chosen = []
    for text in arguments or [f"{REPO / 'scenes' / 'icefield.toml'}:12", f"{REPO / 'scenes' / 'vase.toml'}:0"]:
        path, _, number = text.rpartition(":")
        chosen.append((Path(path), int(number)))
    main(chosen, spp, quick, modes)
