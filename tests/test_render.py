"""Rendering with Mitsuba to EXR: variants, per-frame updates, the sample count of every frame,
headers that say what was done, denoised and raw layers, determinism, standard tools, the
renderer interface, and the match with a reference set.

The reference set is tests/data/references/tiny_ice/. A missing one fails with the command that
makes it:
    .venv/bin/crackle reference bless tests/data/scenes/tiny_ice.toml --frames 3-3 --spp 16 \
        --reference tests/data/references/tiny_ice
"""

from __future__ import annotations

import dataclasses
import functools
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT, REPO
from helpers.cli import run_crackle

from pipeline.check.reference import assert_matches_reference
from pipeline.crack.atlas import Atlas
from pipeline.render import backend
from pipeline.render.backend import RenderError, open_renderer
from pipeline.render.exr import read_exr
from pipeline.render.variants import choose_variant, probe_variant
from pipeline.scene.loader import load_scene
from pipeline.stages.request import RenderRequest
from pipeline.stages.sequence import render_sequence

TINY = REPO / "tests" / "data" / "scenes" / "tiny_ice.toml"
REFERENCES = REPO / "tests" / "data" / "references"
pytestmark = pytest.mark.render

BEAUTY = ("R", "G", "B", "A")


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory, variant: str) -> tuple[Path, object]:
    out = tmp_path_factory.mktemp("tiny")
    scene = load_scene(TINY, Atlas(ATLAS_ROOT))
    summary = render_sequence(scene, RenderRequest((0, 3), out, variant), Atlas(ATLAS_ROOT))
    return out, summary


def test_the_variant_is_probed_and_preferred(variant: str) -> None:
    assert variant in ("cuda_ad_rgb", "llvm_ad_rgb")  # CI installs libllvm19: scalar would be a regression
    assert not probe_variant("no_such_variant")
    with pytest.raises(RenderError, match="does not work on this machine"):
        choose_variant("no_such_variant")


def test_a_sequence_is_written_with_every_layer(rendered: tuple[Path, object], variant: str) -> None:
    out, summary = rendered
    assert [p.name for p in sorted(out.iterdir())] == [f"tiny_ice.{k:04d}.exr" for k in range(4)]
    channels, header = read_exr(out / "tiny_ice.0003.exr")
    assert set(channels) == {"R", "G", "B", "A", "albedo.R", "albedo.G", "albedo.B", "N.X", "N.Y", "N.Z", "depth.Z", "crack.Y"}
    assert channels["R"].dtype == np.float16 and channels["depth.Z"].dtype == np.float32
    assert channels["R"].shape == (32, 48)
    assert header["frame"] == 3 and header["spp"] == 4 and header["variant"] == variant
    assert header["software"].startswith("crackle ") and len(header["sceneHash"]) == 16 and header["fps"] == 4.0
    assert "wrote 4 frame(s)" in summary.line()


def test_the_header_says_what_was_done(rendered: tuple[Path, object], variant: str) -> None:
    out, _ = rendered
    _, header = read_exr(out / "tiny_ice.0002.exr")
    assert header["sampler"] == "multijitter" and header["integrator"] == "path" and header["maxDepth"] == 16
    assert header["denoiser"] == "none" and header["layers"].startswith("RGBA=raw render")
    assert header["renderer"].startswith("mitsuba 3.") and header["auxNormal"] in ("chain", "first")
    assert header["guideSpp"] == 4 and header["guideSampling"] == "multijitter 4"  # tiny_ice: spp 4, all of them


@pytest.mark.parametrize("spp,expected", [(1, 1), (3, 3), (4, 4), (16, 4), (17, 5), (64, 16), (1024, 256)])
def test_the_guide_pass_takes_a_quarter_of_the_samples(spp: int, expected: int) -> None:
    """Issue 34, part 3: a quarter of the beauty's samples, at least 4, never more than it has."""
    from pipeline.render.mitsuba_backend import guide_sample_count

    assert guide_sample_count(spp) == expected


@pytest.mark.parametrize("guide_spp", [0, 2, 16])
def test_the_guide_pass_renders_the_layers_at_its_count(variant: str, guide_spp: int) -> None:
    """The layers come from their own pass at ``render.guide_spp`` (0: the default count): the
    crack mask's coverage takes values in steps of one over that count; the beauty is unchanged."""
    from pipeline.render.mitsuba_backend import MitsubaRenderer
    from pipeline.stages.frames import frame_geometry, prepare

    scene = load_scene(TINY, Atlas(ATLAS_ROOT))
    scene = dataclasses.replace(scene, render=dataclasses.replace(scene.render, guide_spp=guide_spp))
    objects = frame_geometry(prepare(scene), scene.frame_time(3))
    renderer = MitsubaRenderer(scene, ("albedo", "N", "crack"), variant, (48, 32), 16)
    frame = renderer.render(objects, scene.frame_time(3), scene.frame_seed(3))
    renderer.close()
    count = guide_spp or 4
    assert renderer.settings()["guideSpp"] == count
    coverage = frame.layers["crack"][..., 0] * count
    assert 0 < coverage.max() and np.allclose(coverage, np.round(coverage), atol=1e-4)
    plain = MitsubaRenderer(scene, (), variant, (48, 32), 16).render(objects, scene.frame_time(3), scene.frame_seed(3))
    assert np.array_equal(plain.beauty, frame.beauty)  # the guides take nothing from the beauty's samples
    assert 0.0 < frame.guide_seconds < frame.seconds and plain.guide_seconds == 0.0  # timed apart, within the render


def test_the_crack_mask_grows_from_nothing(rendered: tuple[Path, object]) -> None:
    out, _ = rendered
    masks = [read_exr(out / f"tiny_ice.{k:04d}.exr")[0]["crack.Y"] for k in range(4)]
    assert masks[0].sum() == 0.0  # before the strike: crack walls are a placeholder, never hit
    assert masks[3].sum() > masks[1].sum() > 0.0
    assert 0.0 <= masks[3].min() and masks[3].max() <= 1.0


def test_a_re_render_is_bit_identical(rendered: tuple[Path, object], variant: str, tmp_path: Path) -> None:
    out, _ = rendered
    scene = load_scene(TINY, Atlas(ATLAS_ROOT))
    render_sequence(scene, RenderRequest((2, 3), tmp_path, variant), Atlas(ATLAS_ROOT))
    for k in (2, 3):
        first, _ = read_exr(out / f"tiny_ice.{k:04d}.exr")
        second, _ = read_exr(tmp_path / f"tiny_ice.{k:04d}.exr")
        for name in first:
            assert np.array_equal(first[name], second[name]), name


@pytest.mark.parametrize("spp", [24, 40])
def test_every_frame_of_a_sequence_is_rendered_at_its_samples(variant: str, tmp_path: Path, spp: int) -> None:
    """Frame N of a sequence is bit-identical to frame N rendered alone, and its header's spp is
    the count used (the crack-mask pass once reset every later frame to 16 samples)."""
    scene = load_scene(TINY, Atlas(ATLAS_ROOT))
    render_sequence(scene, RenderRequest((1, 3), tmp_path / "sequence", variant, spp=spp), Atlas(ATLAS_ROOT))
    render_sequence(scene, RenderRequest((3, 3), tmp_path / "alone", variant, spp=spp), Atlas(ATLAS_ROOT))
    together, header = read_exr(tmp_path / "sequence" / "tiny_ice.0003.exr")
    alone, alone_header = read_exr(tmp_path / "alone" / "tiny_ice.0003.exr")
    assert header["spp"] == alone_header["spp"] == spp  # the count asked for, exactly
    # multijitter stratifies 40 as 36 + 4 (it would take 42 in one pass): two passes, each seeded.
    assert header["sampling"] == ("multijitter 24" if spp == 24 else "multijitter 36 + 4 (40 spp)")
    for name in alone:
        if name.split(".")[0] in ("albedo", "N"):
            # The auxiliary layers are normalized sums whose float32 rounding can differ by an ulp
            # between a kernel compiled fresh and one replayed (measured: 1-2 pixels of 1536, 1e-7).
            np.testing.assert_allclose(together[name], alone[name], rtol=0, atol=1e-6, err_msg=name)
        else:
            assert np.array_equal(together[name], alone[name]), name
    # And the samples really were taken: fewer samples are measurably noisier than these.
    render_sequence(scene, RenderRequest((3, 3), tmp_path / "few", variant, spp=4), Atlas(ATLAS_ROOT))
    few, _ = read_exr(tmp_path / "few" / "tiny_ice.0003.exr")
    assert not np.array_equal(few["R"], alone["R"])


def test_denoised_frames_keep_the_raw_render(variant: str, tmp_path: Path) -> None:
    scene = load_scene(TINY, Atlas(ATLAS_ROOT))
    render_sequence(scene, RenderRequest((3, 3), tmp_path / "raw", variant), Atlas(ATLAS_ROOT))
    render_sequence(scene, RenderRequest((3, 3), tmp_path / "clean", variant, denoise=True), Atlas(ATLAS_ROOT))
    raw, _ = read_exr(tmp_path / "raw" / "tiny_ice.0003.exr")
    clean, header = read_exr(tmp_path / "clean" / "tiny_ice.0003.exr")
    assert {f"noisy.{c}" for c in BEAUTY} <= set(clean)
    assert header["denoiser"].startswith("oidn 2.") and "albedo+normal" in header["denoiser"]
    assert header["layers"].startswith("RGBA=denoised beauty; noisy.RGBA=raw render")
    for c in BEAUTY:  # the raw layer is exactly what an undenoised render writes as its beauty
        assert np.array_equal(clean[f"noisy.{c}"], raw[c]), c
    assert not np.array_equal(clean["R"], raw["R"])
    # Denoising removes noise: the image is smoother (less pixel-to-pixel variation).
    rough = lambda c: float(np.abs(np.diff(c.astype(np.float64), axis=1)).mean())  # noqa: E731
    assert rough(clean["G"]) < rough(raw["G"])


def _tool(name: str) -> str:
    path = shutil.which(name)
    assert path, f"{name} is missing: install Debian's openexr and openimageio-tools (.ci/setup does)"
    return path


def test_standard_tools_read_the_names(rendered: tuple[Path, object]) -> None:
    out, _ = rendered
    frame = out / "tiny_ice.0003.exr"
    header = subprocess.run([_tool("exrheader"), str(frame)], capture_output=True, text=True, check=True).stdout
    for needle in ("albedo.R", "N.X", "depth.Z", "crack.Y", "zip", "sceneHash", "variant", "software", "sampler", "denoiser"):
        assert needle in header, needle
    info = subprocess.run([_tool("oiiotool"), "--info", "-v", str(frame)], capture_output=True, text=True, check=True).stdout
    assert " ".join(info.split()).count("48 x 32, 12 channel") == 1
    for needle in ("crack.Y (float)", "depth.Z (float)", "R (half)", "frame: 3", "spp: 4", 'variant: "'):
        assert needle in info, needle


def test_the_render_matches_its_reference_set(tmp_path: Path, variant: str) -> None:
    """The golden-image check, written as users write theirs (issue 12, part 5). One set serves
    every variant: the frames carry their noise, and another variant's render differs from the
    reference by noise, as another seed does (the noise test of pipeline.check.diff)."""
    report = assert_matches_reference(TINY, REFERENCES / "tiny_ice", tmp_path / "report", atlas=Atlas(ATLAS_ROOT))
    assert [frame.mode for frame in report.frames] == ["noise"] and (tmp_path / "report" / "index.html").is_file()


def test_the_sequence_loop_takes_any_backend(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(backend.BACKENDS, "fake", "fake_backend:FakeRenderer")
    scene = load_scene(TINY, Atlas(ATLAS_ROOT))
    summary = render_sequence(scene, RenderRequest((0, 3), tmp_path, "none", backend="fake"), Atlas(ATLAS_ROOT))
    channels, header = read_exr(summary.paths[-1])
    assert header["renderer"] == "fake 1.0" and header["spp"] == 1 and header["denoiser"] == "none"
    assert set(channels) >= {"R", "albedo.R", "crack.Y"}
    first, _ = read_exr(summary.paths[0])
    assert first["R"].max() == 0.0 < channels["R"].max()  # the crack grew between frame 0 and 3
    with pytest.raises(RenderError, match="unknown renderer backend 'nope'"):
        open_renderer(scene, (), "none", backend="nope")


run = functools.partial(run_crackle, timeout=900)


def test_cli_render_overrides_and_summary(tmp_path: Path) -> None:
    result = run(
        "render", str(TINY), "--frames", "2-3", "--spp", "2", "--resolution", "24x16", "--out", str(tmp_path), "--denoise"
    )
    assert result.returncode == 0, result.stderr
    assert "wrote 2 frame(s)" in result.stdout and "per frame" in result.stdout and "denoise" in result.stdout
    assert "2/2" in result.stderr
    channels, header = read_exr(tmp_path / "tiny_ice.0002.exr")
    assert channels["R"].shape == (16, 24) and header["spp"] == 2 and "noisy.R" in channels


@pytest.mark.parametrize(
    "args,message",
    [(["--resolution", "big"], "WIDTHxHEIGHT"), (["--spp", "0"], "whole number > 0"), (["--frames", "3-1"], "frame range")],
)
def test_cli_render_bad_options(tmp_path: Path, args: list[str], message: str) -> None:
    result = run("render", str(TINY), *args, "--out", str(tmp_path / "x"))
    assert result.returncode == 2 and message in result.stderr
    assert not (tmp_path / "x").exists()


def test_the_scalar_fallback_rebuilds_the_scene_per_frame(tmp_path: Path) -> None:
    scene = load_scene(TINY, Atlas(ATLAS_ROOT))
    summary = render_sequence(scene, RenderRequest((0, 2), tmp_path, "scalar_rgb", resolution=(16, 12), spp=2), Atlas(ATLAS_ROOT))
    assert len(summary.paths) == 3
    first, header = read_exr(tmp_path / "tiny_ice.0000.exr")
    last, _ = read_exr(tmp_path / "tiny_ice.0002.exr")
    assert header["variant"] == "scalar_rgb" and first["R"].shape == (12, 16)
    assert first["crack.Y"].sum() == 0.0 and last["crack.Y"].sum() > 0.0
    assert last["albedo.G"].max() > 0.0


def test_scene_overrides_keep_the_model_frozen() -> None:
    scene = load_scene(TINY, Atlas(ATLAS_ROOT))
    with pytest.raises(dataclasses.FrozenInstanceError):
        scene.render.spp = 3  # type: ignore[misc]


@pytest.mark.parametrize("dtype", [np.float32, np.uint32])
@pytest.mark.parametrize("shift", [0, 1, 3, 7, 15])
def test_buffers_handed_to_drjit_are_aligned(dtype, shift: int) -> None:
    from pipeline.render.mitsuba_backend import ALIGNMENT, aligned

    base = np.arange(1000, dtype=dtype)
    values = base[shift : shift + 301]  # a view that starts wherever the shift puts it
    out = aligned(values.reshape(-1, 1), dtype)
    assert out.ctypes.data % ALIGNMENT == 0 and out.dtype == dtype and np.array_equal(out, values)


@pytest.mark.slow
def test_a_sequence_compiles_its_kernel_once(variant: str, tmp_path: Path) -> None:
    """Issue 34: a misaligned mesh buffer made Dr.Jit compile the render kernel again at 3 of the
    ice field's 12 frames; after the first frame, no frame compiles (the summary's kernel counts
    come from Dr.Jit's kernel history, drained by the renderer every frame)."""
    scene = load_scene(REPO / "scenes" / "icefield.toml", Atlas(ATLAS_ROOT))
    request = RenderRequest((0, 7), tmp_path, variant, (64, 36), 1, denoise=True)
    kernels = render_sequence(scene, request, Atlas(ATLAS_ROOT)).as_json()["kernels"]
    if variant.startswith("scalar"):
        pytest.fail("scalar variants compile no kernels; this test needs llvm_ad_rgb or cuda_ad_rgb")
    assert kernels["launched"] >= 2 * 8, kernels  # the beauty's and the guides' kernel in every frame
    assert set(kernels["compiled_at"]) <= {0}, kernels


def test_the_scalar_fallback_renders_clamped_frames_with_mattes_and_maps(tmp_path: Path) -> None:
    """A clamp (a sample of zero radiance divided by nothing) and the Cryptomatte guide (a mask
    negated on a Python bool) once broke scalar variants; a crack drawn as maps renders there too."""
    import dataclasses

    from pipeline.stages.graph import SceneGraph

    scene = load_scene(REPO / "scenes" / "ramp.toml", Atlas(ATLAS_ROOT))
    wall = scene.objects[1]
    wall = dataclasses.replace(wall, cracks=tuple(dataclasses.replace(c, lod="maps") for c in wall.cracks))
    scene = dataclasses.replace(scene, objects=(scene.objects[0], wall, scene.objects[2]))
    assert scene.render.clamp > 0
    from pipeline.render.cryptomatte import part_names
    from pipeline.render.mitsuba_backend import MitsubaRenderer
    from pipeline.stages.cache import StageCache

    renderer = MitsubaRenderer(scene, ("crack", "cryptomatte"), "scalar_rgb", (32, 18), 2, guide_spp=2)
    try:
        frame = renderer.render(SceneGraph(scene, Atlas(ATLAS_ROOT), StageCache(None)).objects_at(0), 0.0, 1)
    finally:
        renderer.close()
    assert np.isfinite(frame.beauty).all() and frame.beauty[..., :3].max() > 0
    names = part_names(scene)
    coverage = frame.layers["cryptomatte"]
    assert coverage.shape == (18, 32, len(names)) and np.all(coverage.sum(axis=-1) <= 1.0 + 1e-6)
    walls = coverage[..., names.index("wall/crack")] + coverage[..., names.index("ramp/crack")]
    assert np.allclose(walls, frame.layers["crack"][..., 0], atol=1e-6)
