"""Rendering with Mitsuba to EXR: variants, per-frame mesh updates, AOVs, headers, determinism,
standard tools, and a golden image.

Golden images belong to a variant (scalar and llvm images differ): tests/data/golden/<variant>/.
A missing reference fails; regenerate with
    CRACKLE_REGENERATE_GOLDEN=1 .venv/bin/python -m pytest tests/test_render.py -k golden
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT, REPO

from pipeline.crack.atlas import Atlas
from pipeline.render.exr import read_exr
from pipeline.render.mitsuba_backend import bsdf_dict, choose_variant, probe_variant
from pipeline.scene.loader import load_scene
from pipeline.scene.model import Material
from pipeline.stages.sequence import render_sequence

TINY = REPO / "tests" / "data" / "scenes" / "tiny_ice.toml"
GOLDEN = REPO / "tests" / "data" / "golden"


@pytest.fixture(scope="module")
def variant() -> str:
    return choose_variant("auto")


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory, variant: str) -> tuple[Path, object]:
    out = tmp_path_factory.mktemp("tiny")
    scene = load_scene(TINY, Atlas(ATLAS_ROOT))
    summary = render_sequence(scene, (0, 3), out, variant, atlas=Atlas(ATLAS_ROOT))
    return out, summary


def test_the_variant_is_probed_and_preferred(variant: str) -> None:
    assert variant in ("cuda_ad_rgb", "llvm_ad_rgb")  # CI installs libllvm19: scalar would be a regression
    assert not probe_variant("no_such_variant")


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


def test_the_crack_mask_grows_from_nothing(rendered: tuple[Path, object]) -> None:
    out, _ = rendered
    masks = [read_exr(out / f"tiny_ice.{k:04d}.exr")[0]["crack.Y"] for k in range(4)]
    assert masks[0].sum() == 0.0  # before the strike: crack walls are a placeholder, never hit
    assert masks[3].sum() > masks[1].sum() > 0.0
    assert 0.0 <= masks[3].min() and masks[3].max() <= 1.0


def test_a_re_render_is_bit_identical(rendered: tuple[Path, object], variant: str, tmp_path: Path) -> None:
    out, _ = rendered
    scene = load_scene(TINY, Atlas(ATLAS_ROOT))
    render_sequence(scene, (2, 3), tmp_path, variant, atlas=Atlas(ATLAS_ROOT))
    for k in (2, 3):
        first, _ = read_exr(out / f"tiny_ice.{k:04d}.exr")
        second, _ = read_exr(tmp_path / f"tiny_ice.{k:04d}.exr")
        for name in first:
            assert np.array_equal(first[name], second[name]), name


def _tool(name: str) -> str:
    path = shutil.which(name)
    assert path, f"{name} is missing: install Debian's openexr and openimageio-tools (.ci/setup does)"
    return path


def test_standard_tools_read_the_names(rendered: tuple[Path, object]) -> None:
    out, _ = rendered
    frame = out / "tiny_ice.0003.exr"
    header = subprocess.run([_tool("exrheader"), str(frame)], capture_output=True, text=True, check=True).stdout
    for needle in ("albedo.R", "N.X", "depth.Z", "crack.Y", "zip", "sceneHash", "variant", "software"):
        assert needle in header, needle
    info = subprocess.run([_tool("oiiotool"), "--info", "-v", str(frame)], capture_output=True, text=True, check=True).stdout
    assert " ".join(info.split()).count("48 x 32, 12 channel") == 1
    for needle in ("crack.Y (float)", "depth.Z (float)", "R (half)", "frame: 3", "spp: 4", 'variant: "'):
        assert needle in info, needle


def test_golden_image(rendered: tuple[Path, object], variant: str) -> None:
    out, _ = rendered
    reference = GOLDEN / variant / "tiny_ice.0003.exr"
    if os.environ.get("CRACKLE_REGENERATE_GOLDEN"):
        reference.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(out / "tiny_ice.0003.exr", reference)
    assert reference.exists(), (f"no golden image at {reference}; regenerate with "
                                "CRACKLE_REGENERATE_GOLDEN=1 .venv/bin/python -m pytest tests/test_render.py -k golden")
    test, _ = read_exr(out / "tiny_ice.0003.exr")
    golden, _ = read_exr(reference)
    rgb = lambda c: np.stack([c["R"], c["G"], c["B"]], -1).astype(np.float64)  # noqa: E731
    error = np.abs(rgb(test) - rgb(golden)).mean() / max(rgb(golden).mean(), 1e-9)
    assert error < 0.02, f"mean relative RGB error {error:.4f} against {reference}"
    overlap = np.minimum(test["crack.Y"], golden["crack.Y"]).sum() / max(np.maximum(test["crack.Y"], golden["crack.Y"]).sum(), 1e-9)
    assert overlap > 0.9


@pytest.mark.parametrize(
    "material,expected",
    [
        (Material("glass"), {"type": "dielectric", "int_ior": 1.5}),
        (Material("ice"), {"type": "dielectric", "int_ior": 1.31}),
        (Material("ice", frosted=True, roughness=0.3), {"type": "roughdielectric", "alpha": 0.3}),
        (Material("stone"), {"type": "diffuse"}),
        (Material("clay", roughness=0.4), {"type": "roughplastic", "alpha": 0.4}),
        (Material("metal"), {"type": "roughconductor"}),
    ],
)
def test_materials(material: Material, expected: dict) -> None:
    bsdf = bsdf_dict(material)
    assert all(bsdf[k] == v for k, v in expected.items())


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *args], capture_output=True, text=True,
                          env={**os.environ, "CRACKLE_ATLAS": str(ATLAS_ROOT)}, check=False, timeout=900)


def test_cli_render_overrides_and_summary(tmp_path: Path) -> None:
    result = run("render", str(TINY), "--frames", "2-3", "--spp", "2", "--resolution", "24x16", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert "wrote 2 frame(s)" in result.stdout and "per frame" in result.stdout
    assert "2/2" in result.stderr
    channels, header = read_exr(tmp_path / "tiny_ice.0002.exr")
    assert channels["R"].shape == (16, 24) and header["spp"] == 2


@pytest.mark.parametrize("args,message", [(["--resolution", "big"], "WIDTHxHEIGHT"), (["--spp", "0"], "whole number > 0"),
                                          (["--frames", "3-1"], "frame range")])
def test_cli_render_bad_options(tmp_path: Path, args: list[str], message: str) -> None:
    result = run("render", str(TINY), *args, "--out", str(tmp_path / "x"))
    assert result.returncode == 2 and message in result.stderr
    assert not (tmp_path / "x").exists()


def test_the_scalar_fallback_rebuilds_the_scene_per_frame(tmp_path: Path) -> None:
    scene = load_scene(TINY, Atlas(ATLAS_ROOT))
    summary = render_sequence(scene, (0, 2), tmp_path, "scalar_rgb", resolution=(16, 12), spp=2, atlas=Atlas(ATLAS_ROOT))
    assert len(summary.paths) == 3
    first, header = read_exr(tmp_path / "tiny_ice.0000.exr")
    last, _ = read_exr(tmp_path / "tiny_ice.0002.exr")
    assert header["variant"] == "scalar_rgb" and first["R"].shape == (12, 16)
    assert first["crack.Y"].sum() == 0.0 and last["crack.Y"].sum() > 0.0
