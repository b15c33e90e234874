"""Thresholds that know noise from change (issue 12, part 3).

For every shipped scene, re-renders of its reference set with 10 other seeds pass; each change
of :data:`noise_cases.CASES` fails, as its own test. Then the statistics on synthetic frames
(noise of a known variance passes; a shift, a one-signed shift and a spread fail) and the
variance estimate against an independent truth: the spread of many seeds.
The table of margins: ``.venv/bin/python tests/bench/bench_noise.py``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT, REPO
from hypothesis import given, settings
from hypothesis import strategies as st
from noise_cases import CASES, anchor_point, changed_scene, screen_x

from pipeline.check.diff import Thresholds, noise_tests, pixel_statistics
from pipeline.check.reference import check_set, read_provenance, settings_of
from pipeline.crack.atlas import Atlas
from pipeline.render.backend import RenderError, open_renderer
from pipeline.render.variants import choose_variant
from pipeline.scene.loader import load_scene
from pipeline.stages.cache import StageCache
from pipeline.stages.request import RenderRequest
from pipeline.stages.sequence import render_sequence

pytestmark = pytest.mark.render

SCENES = ("icefield", "vase")
#: The vase's crack is finished long before its frame: one frame later is the same crack.
NOT_APPLICABLE = {("vase", "later")}


@pytest.fixture(scope="module")
def stage_cache(tmp_path_factory: pytest.TempPathFactory) -> StageCache:
    return StageCache(tmp_path_factory.mktemp("noise-cache"))


#: The frames the tables check: the ice field's set holds 11-12; its frame 12 (the crack still
#: growing) alone keeps the 36 checks inside the suite's time.
TABLE_FRAMES = {"icefield": (12, 12), "vase": None}


def _check(name: str, scene, stage_cache: StageCache):
    report, _ = check_set(
        scene,
        REPO / "scenes" / "references" / name,
        choose_variant("auto"),
        Atlas(ATLAS_ROOT),
        stage_cache,
        frames=TABLE_FRAMES[name],
    )
    return report


def _scene(name: str):
    return load_scene(REPO / "scenes" / f"{name}.toml", Atlas(ATLAS_ROOT))


@pytest.mark.parametrize("name", SCENES)
@pytest.mark.parametrize("seed", range(1, 11))
def test_another_seed_passes(name: str, seed: int, stage_cache: StageCache) -> None:
    scene = _scene(name)
    report = _check(name, dataclasses.replace(scene, seed=scene.seed + 1000 * seed), stage_cache)
    scores = [frame.metrics["noise"]["score"] for frame in report.frames]
    assert report.passed and all(frame.mode == "noise" for frame in report.frames), [f.failures for f in report.frames]
    assert max(scores) < 1.0


@pytest.mark.parametrize("name,case", [(n, c) for n in SCENES for c in CASES if (n, c) not in NOT_APPLICABLE])
def test_a_change_fails(name: str, case: str, stage_cache: StageCache) -> None:
    scene = _scene(name)
    settings = settings_of(read_provenance(scene, REPO / "scenes" / "references" / name))
    frame = (TABLE_FRAMES[name] or settings.frames)[0]
    changed = changed_scene(scene, case, Atlas(ATLAS_ROOT), frame, settings.resolution)
    report = _check(name, changed, stage_cache)
    assert not report.passed, f"{CASES[case]} passed: {[f.metrics['noise'] for f in report.frames]}"
    assert all(not frame.passed for frame in report.frames), "every frame of the set sees the change"


def test_what_does_not_apply_is_said() -> None:
    scene = _scene("vase")
    assert changed_scene(scene, "later", Atlas(ATLAS_ROOT), 0, (96, 72)) is None


@pytest.mark.parametrize("name", SCENES)
def test_the_anchor_moves_two_pixels_on_screen(name: str) -> None:
    atlas = Atlas(ATLAS_ROOT)
    scene = _scene(name)
    settings = settings_of(read_provenance(scene, REPO / "scenes" / "references" / name))
    moved = changed_scene(scene, "anchor", atlas, settings.frames[0], settings.resolution)
    time = scene.frame_time(settings.frames[0])
    shift = screen_x(scene, anchor_point(moved, atlas), time) - screen_x(scene, anchor_point(scene, atlas), time)
    pixels = shift * settings.resolution[0] / scene.render.resolution[0]
    assert 1.5 < abs(pixels) < 2.5, pixels


# --- the statistics on synthetic frames ---------------------------------------------------------


def _noisy(rng: np.random.Generator, mean: np.ndarray, sigma: float, spp: int) -> tuple[np.ndarray, np.ndarray]:
    """A pixel mean of ``spp`` normal samples per pixel, and its estimated variance."""
    samples = mean[..., None] + sigma * rng.standard_normal(mean.shape + (spp,))
    return samples.mean(axis=-1), samples.var(axis=-1, ddof=1) / spp


def _score(reference, test, spp: int = 16) -> float:
    t, var_t = pixel_statistics(reference[0], test[0], reference[1], test[1], spp - 1, spp - 1, Thresholds())
    count = sum(score.size for _, _, score, _, _ in noise_tests(t, var_t, 1e-3, 1))
    return max(float(score.max()) for _, _, score, _, _ in noise_tests(t, var_t, 1e-3, count))


# Derandomized like the suite's other properties: noise alone fails the check now and then by
# design (measured: 3 of 800 frames at sigma 0.3 and 1.0 against the 1 in 1,000 it is set for), so
# a search of fresh seeds on every run fails one CI run in a dozen or so.
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), sigma=st.floats(0.01, 1.0))
def test_noise_of_a_known_variance_passes(seed: int, sigma: float) -> None:
    rng = np.random.default_rng(seed)
    mean = rng.uniform(0.2, 2.0, (48, 64, 3))
    assert _score(_noisy(rng, mean, sigma, 16), _noisy(rng, mean, sigma, 16)) < 1.0


@pytest.mark.parametrize("change", ["block", "global", "spread", "no noise"])
def test_changes_beyond_noise_fail(change: str) -> None:
    rng = np.random.default_rng(1)
    mean = rng.uniform(0.2, 2.0, (48, 64, 3))
    sigma = 0.0 if change == "no noise" else 0.3
    moved = mean.copy()
    if change == "block":  # a 4 x 4 patch brighter by 2 of its pixels' standard deviations
        moved[8:12, 8:12] += 2 * sigma / 4
    elif change == "global":  # everything 1 % brighter: far below a pixel's noise (7.5 %)
        moved *= 1.01
    elif change == "spread":  # texture detail moved a little, no one direction: a sub-pixel camera turn
        moved += rng.choice([-1.0, 1.0], mean.shape) * 0.15
    else:  # a frame without noise (the sky) changed beyond the tolerance (0.2 %)
        moved *= 1.005
    assert _score(_noisy(rng, mean, sigma, 16), _noisy(rng, moved, sigma, 16)) > 1.0


def test_a_difference_inside_the_tolerance_is_none() -> None:
    mean = np.full((16, 16, 3), 1.0)
    zero = np.zeros_like(mean)
    assert _score((mean, zero), (mean * 1.001, zero)) == 0.0


def test_the_variance_estimate_matches_the_spread_of_seeds(tmp_path: Path) -> None:
    """The independent truth: the variance of a pixel over seeds against the mean of the
    per-render estimates from second moments (6 seeds). Stratified samples make the estimate err high."""
    from pipeline.render.exr import read_exr

    atlas = Atlas(ATLAS_ROOT)
    scene = load_scene(REPO / "tests" / "data" / "scenes" / "tiny_ice.toml", atlas)
    cache = StageCache(tmp_path / "cache")
    means, estimates = [], []
    for seed in range(6):
        out = tmp_path / str(seed)
        render_sequence(
            dataclasses.replace(scene, seed=seed),
            RenderRequest((3, 3), out, choose_variant("auto"), spp=8, variance=True),
            atlas,
            cache,
        )
        channels, header = read_exr(out / "tiny_ice.0003.exr")
        means.append(np.stack([channels[c] for c in "RGB"], -1).astype(np.float64))
        estimates.append(np.stack([channels[f"variance.{c}"] for c in "RGB"], -1).astype(np.float64))
    assert "second moments" in header["variance"]
    spread = np.var(np.stack(means), axis=0, ddof=1).mean()
    estimated = np.mean(estimates)
    assert 0.9 < estimated / spread < 3.0, (estimated, spread)


def test_a_backend_without_moments_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    from pipeline.render import backend

    monkeypatch.setitem(backend.BACKENDS, "fake", "fake_backend:FakeRenderer")
    scene = load_scene(REPO / "tests" / "data" / "scenes" / "tiny_ice.toml", Atlas(ATLAS_ROOT))
    with pytest.raises(RenderError, match="cannot render second moments"):
        open_renderer(scene, (), "none", backend="fake", moments=True)
