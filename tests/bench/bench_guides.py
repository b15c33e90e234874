"""Benchmark: what the denoiser's guides cost (issue 34, part 3). Prints JSON per resolution.

    .venv/bin/python tests/bench/bench_guides.py [scene.toml] [WxH ...] [--repeat N] [--guide-spp A,B,...]
    .venv/bin/python tests/bench/bench_guides.py --quality [scene.toml:frame ...] [--seeds N] [--reference-spp N]
        [--guide-spp A,B,...]

Per resolution and guide sample count, the scene's first frame rendered ``--repeat`` times (after
one untimed render that compiles the kernels) with the layers a denoised render makes: the
renderer times its beauty pass and its guide pass apart (``RenderedFrame.guide_seconds``), so the
two are measured in the same frames. ``guide_share`` is the fastest guide pass over the fastest
beauty pass (interference on a shared machine only adds time; whole-render CPU times here moved by
+-20 % between runs). Before issue 34 the layers were traced in the beauty's own kernel: then
``tests/bench/bench_render.py``-style whole renders with and without them measured +40 % / +28 %.

``--quality``: the denoised frame at the scene's own settings, with guides from every sample (as
before issue 34: ``guide_spp`` = the beauty's) and from the guide pass's fewer samples, over
``--seeds`` seeds each, against one reference (bench_quality's: two multijitter renders of
``--reference-spp``, kept under renders/bench/ for the next run): mean LDR-FLIP, crack contrast kept (bench_quality's
measures) and the crack mask's overlap (IoU of mask > 0.5) with the reference's, their spread
over the seeds being the noise the settings are compared within. ``--guide-spp`` lists the guide
counts to compare (default: the beauty's and the default guide pass's).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from pipeline.crack.atlas import Atlas  # noqa: E402
from pipeline.render.mitsuba_backend import MitsubaRenderer  # noqa: E402
from pipeline.render.variants import choose_variant  # noqa: E402
from pipeline.scene.loader import load_scene  # noqa: E402
from pipeline.stages.frames import frame_geometry, prepare  # noqa: E402
from pipeline.stages.sequence import frame_layers  # noqa: E402


def quality(argv: list[str]) -> None:

    import numpy as np
    from bench_quality import crack_contrast, flip_ldr, reference

    from pipeline.render.denoise import denoise
    from pipeline.render.mitsuba_backend import guide_sample_count

    options = {"--seeds": "4", "--reference-spp": "256", "--guide-spp": ""}
    for flag in options:
        if flag in argv:
            at = argv.index(flag)
            options[flag] = argv[at + 1]
            argv = argv[:at] + argv[at + 2 :]
    seeds, reference_spp = int(options["--seeds"]), int(options["--reference-spp"])
    noisy = "--noisy-guides" in argv
    argv = [a for a in argv if a != "--noisy-guides"]
    targets = argv or [f"{REPO / 'scenes' / 'icefield.toml'}:12", f"{REPO / 'scenes' / 'vase.toml'}:0"]
    for target in targets:
        path, _, number_text = target.rpartition(":")
        scene = load_scene(Path(path), Atlas.default())
        number = int(number_text)
        variant = choose_variant(scene.render.variant)
        t = scene.frame_time(number)
        objects = frame_geometry(prepare(scene), t)
        # bench_quality's reference: two multijitter renders averaged, kept under renders/bench/.
        ref_image, ref_mask = reference(scene, number, variant, reference_spp)
        ref_contrast = crack_contrast(ref_image, ref_mask)
        spp = scene.render.spp
        counts = [int(c) for c in options["--guide-spp"].split(",") if c] or [spp, guide_sample_count(spp)]
        for guide_spp in counts:
            label = (
                "every sample"
                if guide_spp == spp
                else ("guide pass (default)" if guide_spp == guide_sample_count(spp) else "guide pass")
            )
            renderer = MitsubaRenderer(scene, ("albedo", "N", "crack"), variant, guide_spp=guide_spp)
            flips, kept, overlaps = [], [], []
            for seed in range(seeds):
                rendered = renderer.render(objects, t, 100 + seed)
                image = denoise(
                    rendered.beauty[..., :3],
                    rendered.layers["albedo"],
                    rendered.layers["N"],
                    scene.render.denoise_quality,
                    clean_guides=not noisy,
                )
                flips.append(flip_ldr(ref_image, image)[0])
                kept.append(crack_contrast(image, ref_mask) / ref_contrast)
                mine, theirs = rendered.layers["crack"][..., 0] > 0.5, ref_mask > 0.5
                overlaps.append(float((mine & theirs).sum() / max((mine | theirs).sum(), 1)))
            renderer.close()
            print(
                json.dumps(
                    {
                        "benchmark": "guide quality",
                        "scene": scene.name,
                        "frame": number,
                        "guides": label,
                        "spp": spp,
                        "guide_spp": guide_spp,
                        "clean_aux": not noisy,
                        "flip_mean": round(float(np.mean(flips)), 4),
                        "flip_spread": round(float(np.std(flips, ddof=1)), 4) if seeds > 1 else None,
                        "flips": [round(f, 4) for f in flips],
                        "crack_contrast_kept_mean": round(float(np.mean(kept)), 3),
                        "crack_contrast_kept_min": round(float(np.min(kept)), 3),
                        "crack_mask_iou_mean": round(float(np.mean(overlaps)), 3),
                        "crack_mask_iou_min": round(float(np.min(overlaps)), 3),
                    }
                ),
                flush=True,
            )


def main(argv: list[str]) -> None:
    if "--quality" in argv:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        quality([a for a in argv if a != "--quality"])
        return
    options = {"--repeat": "3", "--guide-spp": ""}
    for flag in options:
        if flag in argv:
            at = argv.index(flag)
            options[flag] = argv[at + 1]
            argv = argv[:at] + argv[at + 2 :]
    repeat = int(options["--repeat"])
    counts = [int(c) for c in options["--guide-spp"].split(",") if c] or [None]
    scene_path = Path(argv[0]) if argv else REPO / "scenes" / "vase.toml"
    sizes = [tuple(int(v) for v in text.split("x")) for text in argv[1:]] or [(320, 180), (640, 360)]
    scene = load_scene(scene_path, Atlas.default())
    variant = choose_variant(scene.render.variant)
    number = scene.render.frames[0]
    t = scene.frame_time(number)
    objects = frame_geometry(prepare(scene), t)
    produced, _ = frame_layers(scene, denoised=True)
    seed = scene.frame_seed(number)
    for size, guide_spp in [(size, count) for size in sizes for count in counts]:
        renderer = MitsubaRenderer(scene, produced, variant, size, guide_spp=guide_spp)
        renderer.render(objects, t, seed)  # compiles both passes' kernels
        frames = [renderer.render(objects, t, seed) for _ in range(repeat)]
        settings = renderer.settings()
        renderer.close()
        beauty = [frame.seconds - frame.guide_seconds for frame in frames]
        guides = [frame.guide_seconds for frame in frames]
        print(
            json.dumps(
                {
                    "benchmark": "guides",
                    "scene": scene.name,
                    "variant": variant,
                    "resolution": list(size),
                    "spp": settings["spp"],
                    "guide_sampling": settings["guideSampling"],
                    "layers": list(produced),
                    "beauty_pass_s": round(min(beauty), 4),
                    "guide_pass_s": round(min(guides), 4),
                    # The fastest of each (interference only ever adds time), and the median of the
                    # frames' own ratios.
                    "guide_share": round(min(guides) / min(beauty), 4),
                    "guide_share_median": round(float(np.median([g / b for g, b in zip(guides, beauty)])), 4),
                }
            ),
            flush=True,
        )


if __name__ == "__main__":
    main(sys.argv[1:])
