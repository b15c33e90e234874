"""The noise test's table (issue 12, part 3): every shipped scene against its reference set.

    .venv/bin/python tests/bench/bench_noise.py [icefield] [vase]

Per row: the case (another seed, or a change of tests/noise_cases.py), the frame, the verdict, the
worst statistic (layer, channel, statistic, block), its score (|Z| / limit: > 1 differs) and the
margin: limit / |Z| for a case that must pass, |Z| / limit for one that must fail. Also FLIP and
crack IoU, which the noise mode shows but does not judge.
"""

from __future__ import annotations

import dataclasses
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests"))

from noise_cases import CASES, changed_scene  # noqa: E402

from pipeline.check.reference import check_set, read_provenance, settings_of  # noqa: E402
from pipeline.crack.atlas import Atlas  # noqa: E402
from pipeline.render.variants import choose_variant  # noqa: E402
from pipeline.scene.loader import load_scene  # noqa: E402
from pipeline.stages.cache import StageCache  # noqa: E402


def main(names: list[str]) -> None:
    atlas = Atlas.default()
    variant = choose_variant("auto")
    with tempfile.TemporaryDirectory() as scratch:
        cache = StageCache(Path(scratch))
        print("| scene | case | frame | verdict | worst (layer.channel statistic block) | score | margin | FLIP | crack IoU |")
        print("|---|---|---|---|---|---|---|---|---|")
        for name in names:
            scene = load_scene(REPO / "scenes" / f"{name}.toml", atlas)
            folder = REPO / "scenes" / "references" / name
            settings = settings_of(read_provenance(scene, folder))
            cases = [(f"seed +{1000 * k}", dataclasses.replace(scene, seed=scene.seed + 1000 * k), True) for k in range(1, 11)]
            for case in CASES:
                changed = changed_scene(scene, case, atlas, settings.frames[0], settings.resolution)
                cases.append((case, changed, False))
            for label, case_scene, must_pass in cases:
                if case_scene is None:
                    print(f"| {name} | {label} | - | not applicable (the crack has stopped growing) | | | | | |")
                    continue
                began = time.perf_counter()
                report, _ = check_set(case_scene, folder, variant, atlas, cache)
                for frame in report.frames:
                    noise = frame.metrics["noise"]
                    layer = max((k for k in noise if k != "score"), key=lambda k: noise[k]["score"])
                    worst = noise[layer]
                    score = noise["score"]
                    margin = (1 / score if score else float("inf")) if must_pass else score
                    ok = frame.passed == must_pass
                    print(
                        f"| {name} | {label} | {frame.frame} | {'passes' if frame.passed else 'fails'}"
                        f"{'' if ok else ' (WRONG)'} "
                        f"| {layer}.{worst['channel']} {worst['statistic']} {worst['block'] or 'frame'} | {score:.3f} "
                        f"| {margin:.2f}x | {frame.metrics['beauty']['flip']:.4f} "
                        f"| {frame.metrics.get('crack', {}).get('iou', '-')} |",
                        flush=True,
                    )
                print(f"<!-- {name} {label}: {time.perf_counter() - began:.1f} s -->", file=sys.stderr)


if __name__ == "__main__":
    main(sys.argv[1:] or ["icefield", "vase"])
