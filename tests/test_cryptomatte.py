"""Cryptomatte ID mattes (issue 37, part 2), checked by a reader written here from the specification
(Psyop's Cryptomatte 1.1.0): its own MurmurHash3, its own float conversion, its own decoding."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.crack.atlas import Atlas
from pipeline.render import cryptomatte

# --- an independent reader, from the specification -------------------------------------------------


def murmur3_32(data: bytes, seed: int = 0) -> int:
    """MurmurHash3_x86_32, as its reference C code (Austin Appleby, public domain) computes it."""
    c1, c2, mask = 0xCC9E2D51, 0x1B873593, 0xFFFFFFFF
    h = seed & mask
    rounded = len(data) & ~3
    for i in range(0, rounded, 4):
        k = int.from_bytes(data[i : i + 4], "little")
        k = (k * c1) & mask
        k = ((k << 15) | (k >> 17)) & mask
        k = (k * c2) & mask
        h ^= k
        h = ((h << 13) | (h >> 19)) & mask
        h = (h * 5 + 0xE6546B64) & mask
    k = 0
    tail = data[rounded:]
    if len(tail) == 3:
        k ^= tail[2] << 16
    if len(tail) >= 2:
        k ^= tail[1] << 8
    if len(tail) >= 1:
        k ^= tail[0]
        k = (k * c1) & mask
        k = ((k << 15) | (k >> 17)) & mask
        k = (k * c2) & mask
        h ^= k
    h ^= len(data)
    h ^= h >> 16
    h = (h * 0x85EBCA6B) & mask
    h ^= h >> 13
    h = (h * 0xC2B2AE35) & mask
    h ^= h >> 16
    return h


def spec_float(name: str) -> float:
    """The specification's ``hash_to_float``: the hash's bits with the exponent clamped to [1, 254]."""
    value = murmur3_32(name.encode("utf-8"))
    exponent = min(max((value >> 23) & 0xFF, 1), 254)
    bits = (value & 0x807FFFFF) | (exponent << 23)
    return struct.unpack("<f", struct.pack("<I", bits))[0]


def decode(channels: dict[str, np.ndarray], header: dict, type_name: str) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """Each manifest name's matte ``(h, w)`` from an EXR's channels and header: the metadata key
    found by the type's name, the ranks read from ``<type>NN.RGBA`` until a layer is missing."""
    keys = [key.split("/")[1] for key, value in header.items() if key.startswith("cryptomatte/") and value == type_name]
    assert len(keys) == 1, f"no single metadata key names {type_name}"
    key = keys[0]
    assert header[f"cryptomatte/{key}/hash"] == "MurmurHash3_32"
    assert header[f"cryptomatte/{key}/conversion"] == "uint32_to_float32"
    names = json.loads(header[f"cryptomatte/{key}/manifest"])
    pairs = []
    rank = 0
    while f"{type_name}{rank:02d}.R" in channels:
        layer = [channels[f"{type_name}{rank:02d}.{c}"] for c in "RGBA"]
        pairs += [(layer[0], layer[1]), (layer[2], layer[3])]
        rank += 1
    mattes = {}
    for name, hexadecimal in names.items():
        wanted = struct.unpack(">f", bytes.fromhex(hexadecimal))[0]
        mattes[name] = sum(np.where(ids == np.float32(wanted), coverage, 0.0) for ids, coverage in pairs)
    return mattes, names


# --- the module against the reader ------------------------------------------------------------------


@pytest.mark.parametrize("name", ["bunny", "default", "", "vase/crack", "glass é", "a" * 37])
def test_ids_are_the_specifications(name: str) -> None:
    assert cryptomatte.name_hash(name) == murmur3_32(name.encode("utf-8"))
    assert float(cryptomatte.name_id(name)) == spec_float(name)


def test_the_specifications_example_manifest() -> None:
    # Its example: {"bunny":"13851a76", ...} (the hash's bits: the exponent needs no clamp).
    assert json.loads(cryptomatte.manifest(["bunny"])) == {"bunny": "13851a76"}
    assert cryptomatte.layer_key("CryptoObject") == f"{murmur3_32(b'CryptoObject'):08x}"[:7]


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=40))
def test_an_id_is_always_a_normal_float(name: str) -> None:
    value = np.float32(cryptomatte.name_id(name))
    assert np.isfinite(value) and (value == 0 or abs(value) >= np.finfo(np.float32).tiny)
    bits = np.array([value], np.float32).view(np.uint32)[0]
    assert f"{bits:08x}" == json.loads(cryptomatte.manifest([name]))[name]


def test_ranked_layers_keep_each_names_coverage_largest_first() -> None:
    rng = np.random.default_rng(3)
    names = [f"object{k}" for k in range(8)]
    raw = rng.random((5, 7, 9)) * (rng.random((5, 7, 9)) > 0.4)
    shares = raw / raw.sum(axis=-1, keepdims=True)  # the last channel is the background
    coverage = shares[..., :8]
    layers = cryptomatte.ranked_layers("CryptoObject", coverage, names, ranks=10)
    assert list(layers) == [f"CryptoObject{k:02d}" for k in range(5)]
    channels = {f"{layer}.{c}": values[..., k] for layer, values in layers.items() for k, c in enumerate("RGBA")}
    manifest = cryptomatte.header_attributes("CryptoObject", names)
    mattes, listed = decode(channels, manifest, "CryptoObject")
    assert sorted(listed) == sorted(names)
    for k, name in enumerate(names):
        assert np.allclose(mattes[name], coverage[..., k], atol=1e-7)
    pairs = np.concatenate(list(layers.values()), axis=-1).reshape(5, 7, -1, 2)
    assert np.all(np.diff(pairs[..., 1], axis=-1) <= 0)  # ranked
    assert np.allclose(pairs[..., 1].sum(axis=-1), 1.0, atol=1e-6)  # with the background's ID 0
    # Six ranks (the default) keep the six largest shares of each pixel.
    six = cryptomatte.ranked_layers("CryptoObject", coverage, names)
    kept = np.concatenate(list(six.values()), axis=-1).reshape(5, 7, -1, 2)[..., 1]
    assert np.allclose(np.sort(kept, axis=-1)[..., ::-1], np.sort(shares, axis=-1)[..., ::-1][..., :6], atol=1e-7)


def test_ranked_layers_need_one_channel_per_name() -> None:
    with pytest.raises(ValueError, match="3 coverage channels for 2 names"):
        cryptomatte.ranked_layers("CryptoObject", np.zeros((2, 2, 3)), ["a", "b"])


# --- frames: rendered, written, read back by the reader above -------------------------------------------

SCENE = """version = 1
name = "mattes"
seed = 4
[render]
resolution = [{width}, {width}]
spp = {spp}
sampler = "multijitter"
max_depth = 12
aovs = ["crack", "cryptomatte"]
[camera]
fov = 40.0
keys = [{{ time = 0.0, origin = [0.0, 0.0, 4.0], target = [0.0, 0.0, 0.0], up = [0.0, 1.0, 0.0] }}]
[environment]
type = "constant"
radiance = [0.6, 0.6, 0.6]

[[objects]]
name = "floor"
primitive = "box"
size = [1.6, 1.6, 0.2]
translate = [0.0, 0.0, -0.1]
material = {{ type = "stone" }}

[[objects]]
name = "block"
primitive = "box"
size = [0.5, 0.5, 0.02]
translate = [-0.4, 0.4, 0.01]
material = {{ type = "clay" }}

[[objects]]
name = "pane"
primitive = "pane"
size = [0.8, 0.8, 0.1]
translate = [0.35, -0.3, 0.3]
material = "glass"
[[objects.cracks]]
template = "glass/star"
at = [0.35, -0.3, 0.35]
toward = [1.0, 0.0, 0.0]
scale = 0.3
width = 0.03
depth = 0.05
"""


def render_mattes(tmp_path: Path, variant: str, width: int = 40, spp: int = 16):
    from pipeline.render.exr import read_exr
    from pipeline.scene.loader import load_scene
    from pipeline.stages.cache import StageCache
    from pipeline.stages.request import RenderRequest
    from pipeline.stages.sequence import render_sequence

    path = tmp_path / "mattes.toml"
    path.write_text(SCENE.format(width=width, spp=spp))
    atlas = Atlas(ATLAS_ROOT)
    scene = load_scene(path, atlas)
    summary = render_sequence(scene, RenderRequest((0, 0), tmp_path / "out", variant), atlas, StageCache(None))
    channels, header = read_exr(summary.paths[0])
    return scene, channels, header


def test_a_frames_mattes_decode_to_every_name_and_sum_to_its_alpha(tmp_path: Path, variant: str) -> None:
    scene, channels, header = render_mattes(tmp_path, variant)
    mattes, names = decode(channels, header, "CryptoObject")
    assert sorted(names) == sorted(["floor", "floor/crack", "block", "block/crack", "pane", "pane/crack"])
    materials, material_names = decode(channels, header, "CryptoMaterial")
    assert sorted(material_names) == ["clay", "glass", "stone"]
    assert all(f"CryptoObject{k:02d}.{c}" in channels for k in range(3) for c in "RGBA")
    assert int(header["guideSpp"]) == int(header["spp"]) == 16  # coverage from every sample
    # Every attribute crackle writes is in the EXR reference (docs/reference/exr-layers.md).
    from pipeline.layers import HEADER_ATTRIBUTES

    openexr = {"channels", "compression", "dataWindow", "displayWindow", "lineOrder", "pixelAspectRatio"}
    openexr |= {"screenWindowCenter", "screenWindowWidth", "type"}
    documented = {
        name.replace("<key>", key.split("/")[1]) if key.startswith("cryptomatte/") else name
        for name in HEADER_ATTRIBUTES
        for key in header
    }
    undocumented = sorted(key for key in header if key not in openexr and key not in documented)
    assert undocumented == [], f"add them to pipeline.layers.HEADER_ATTRIBUTES: {undocumented}"
    # Every sample is an object's or the environment's (ID 0): the ranks' coverages sum to alpha.
    coverage = sum(channels[f"CryptoObject{k:02d}.{c}"] for k in range(3) for c in "GA")
    assert np.allclose(coverage, channels["A"], atol=1e-5)
    environment = sum(
        np.where(channels[f"CryptoObject{k:02d}.{i}"] == 0.0, channels[f"CryptoObject{k:02d}.{c}"], 0.0)
        for k in range(3)
        for i, c in ("RG", "BA")
    )
    assert environment.max() == pytest.approx(1.0) and environment.min() == 0.0  # the frame has both
    assert np.allclose(sum(mattes.values()) + environment, channels["A"], atol=1e-5)  # at most 6 names a pixel
    # The crack walls' mattes are the crack mask: the same samples, the same specular-chain rule
    # (the pane's crack seen through its own glass counts as crack, not as pane).
    assert mattes["pane/crack"].max() > 0.5 and not mattes["floor/crack"].any() and not mattes["block/crack"].any()
    assert np.allclose(mattes["pane/crack"], channels["crack.Y"], atol=1e-6)
    # Materials are the objects' mattes added up by material.
    assert np.allclose(materials["glass"], mattes["pane"] + mattes["pane/crack"], atol=1e-6)
    assert np.allclose(materials["clay"], mattes["block"], atol=1e-6)


def test_an_objects_matte_is_its_share_of_the_pixels(tmp_path: Path, variant: str) -> None:
    """The clay block's top, seen from straight above, is a square whose pixel coverage is known
    exactly (its 2 cm sides cover under a tenth of a pixel): the matte matches it within the noise
    of 16 stratified samples."""
    width = 40
    scene, channels, header = render_mattes(tmp_path, variant, width=width)
    mattes, _ = decode(channels, header, "CryptoObject")
    # Pinhole: x_pixel = w/2 (1 + x / (d tan(fov/2))), y down the image.
    distance, half_fov = 4.0 - 0.02, np.radians(20.0)

    def pixel(x: float) -> float:
        return 0.5 * width * (1.0 + x / (distance * np.tan(half_fov)))

    left, right = pixel(-0.4 - 0.25), pixel(-0.4 + 0.25)
    top, bottom = width - pixel(0.4 + 0.25), width - pixel(0.4 - 0.25)
    edges = np.arange(width + 1)
    across = np.clip(np.minimum(edges[1:], right) - np.maximum(edges[:-1], left), 0.0, 1.0)
    down = np.clip(np.minimum(edges[1:], bottom) - np.maximum(edges[:-1], top), 0.0, 1.0)
    expected = down[:, None] * across[None, :]
    error = np.abs(mattes["block"] - expected)
    assert error.max() < 0.2 and error.mean() < 0.01
    assert mattes["block"].sum() == pytest.approx(expected.sum(), rel=0.02)


def test_material_names_follow_their_kind() -> None:
    from dataclasses import replace

    from pipeline.render.cryptomatte import part_materials, part_names

    class Spec:
        def __init__(self, name, material, crack_material):
            self.name, self.material, self.crack_material = name, material, crack_material

    from pipeline.scene.model import Material

    clear = Material("glass", (1.0, 1.0, 1.0), None, 1.5)
    frosted = replace(clear, roughness=0.3)
    stone = Material("stone", (0.5, 0.5, 0.5))

    class Scene:
        objects = (Spec("a", clear, frosted), Spec("b", stone, clear), Spec("c", stone, stone))

    assert part_names(Scene) == ["a", "a/crack", "b", "b/crack", "c", "c/crack"]
    assert part_materials(Scene) == ["glass", "glass_2", "stone", "glass", "stone", "stone"]


def test_no_mattes_unless_asked(tmp_path: Path, variant: str) -> None:
    from pipeline.layers import AOVS

    assert "cryptomatte" in AOVS
    (tmp_path / "plain").mkdir()
    scene_text = SCENE.format(width=8, spp=1).replace('aovs = ["crack", "cryptomatte"]', 'aovs = ["crack"]')
    path = tmp_path / "plain" / "mattes.toml"
    path.write_text(scene_text)
    from pipeline.render.exr import read_exr
    from pipeline.scene.loader import load_scene
    from pipeline.stages.cache import StageCache
    from pipeline.stages.request import RenderRequest
    from pipeline.stages.sequence import render_sequence

    atlas = Atlas(ATLAS_ROOT)
    summary = render_sequence(load_scene(path, atlas), RenderRequest((0, 0), tmp_path / "out", variant), atlas, StageCache(None))
    channels, header = read_exr(summary.paths[0])
    assert not any(name.startswith("Crypto") for name in channels)
    assert not any(key.startswith("cryptomatte/") for key in header)


def test_a_reference_render_with_mattes_keeps_moments_for_the_averaged_layers(tmp_path: Path, variant: str) -> None:
    """Second moments (reference renders) are for per-pixel means: the crack layer has them, the
    ranked mattes none, and the coverage still comes whole."""
    from pipeline.render.mitsuba_backend import MitsubaRenderer
    from pipeline.scene.loader import load_scene
    from pipeline.stages.frames import frame_geometry, prepare

    path = tmp_path / "mattes.toml"
    path.write_text(SCENE.format(width=8, spp=4))
    atlas = Atlas(ATLAS_ROOT)
    scene = load_scene(path, atlas)
    renderer = MitsubaRenderer(scene, ("crack", "cryptomatte"), variant, moments=True)
    try:
        frame = renderer.render(frame_geometry(prepare(scene, atlas), 0.0), 0.0, 1)
    finally:
        renderer.close()
    assert set(frame.moments) == {"beauty", "crack"}
    coverage = frame.layers["cryptomatte"]
    assert coverage.shape == (8, 8, 6) and np.all(coverage.sum(axis=-1) <= 1.0 + 1e-6)


PIECES = """
[[objects]]
name = "sheet"
primitive = "pane"
size = [0.9, 0.9, 0.01]
translate = [0.0, 0.0, 0.5]
material = {{ type = "clay" }}
{pieces}
[[objects.cracks]]
template = "glass/star"
at = [0.0, 0.0, 0.505]
toward = [1.0, 0.0, 0.0]
scale = 0.45
width = 0.02
depth = 0.05
"""


def _render_pieces(tmp_path: Path, variant: str, pieces: str):
    from pipeline.render.exr import read_exr
    from pipeline.scene.loader import load_scene
    from pipeline.stages.cache import StageCache
    from pipeline.stages.graph import SceneGraph
    from pipeline.stages.request import RenderRequest
    from pipeline.stages.sequence import render_sequence

    folder = tmp_path / ("pieces" if pieces else "whole")
    folder.mkdir()
    head = SCENE.split("[[objects]]")[0].format(width=48, spp=4)
    (folder / "sheet.toml").write_text(head + PIECES.format(pieces=pieces))
    atlas = Atlas(ATLAS_ROOT)
    scene = load_scene(folder / "sheet.toml", atlas)
    cache = StageCache(None)
    summary = render_sequence(scene, RenderRequest((0, 0), folder / "out", variant), atlas, cache)
    channels, header = read_exr(summary.paths[0])
    return scene, channels, header, SceneGraph(scene, atlas, cache).objects_at(0)[0]


def test_each_piece_has_its_own_matte(tmp_path: Path, variant: str) -> None:
    """Issue 38: an object split into pieces names each (``<object>/piece_<id>``, as export names
    its prim) and its crack walls; the pieces' mattes add up to the object's matte without pieces
    (the same samples), and each lies where its piece is."""
    from pipeline.geometry.object_frame import apply_transform

    scene, channels, header, sheet = _render_pieces(tmp_path, variant, 'pieces = { small = "merge" }')
    _, whole_channels, whole_header, _ = _render_pieces(tmp_path, variant, "")
    mattes, names = decode(channels, header, "CryptoObject")
    whole, _ = decode(whole_channels, whole_header, "CryptoObject")
    ids = sheet.named_pieces
    assert len(ids) >= 3 and set(sheet.surface_pieces.tolist()) <= set(ids)
    assert {f"sheet/piece_{i}" for i in ids} | {f"sheet/piece_{i}/crack" for i in ids} <= set(names)
    pieces = sum(mattes.get(f"sheet/piece_{i}", 0.0) for i in ids)
    walls = sum(mattes.get(f"sheet/piece_{i}/crack", 0.0) for i in ids)
    assert np.allclose(pieces + mattes.get("sheet", 0.0), whole["sheet"], atol=1e-6)
    assert np.allclose(walls + mattes.get("sheet/crack", 0.0), whole["sheet/crack"], atol=1e-6)
    assert not mattes.get("sheet", np.zeros(1)).any()  # every face is a named piece's
    # Seen from straight above: a piece's matte centre is its centroid's pixel (pinhole).
    distance, half_fov, width = 4.0 - 0.51, np.radians(20.0), 48
    rows, columns = np.mgrid[0:width, 0:width] + 0.5
    seen = 0
    for piece in sheet.pieces:
        matte = mattes.get(f"sheet/piece_{piece.id}")
        if matte is None or matte.sum() < 4.0:
            continue
        x, y = apply_transform(scene.objects[0].to_world(), piece.centroid[None])[0, :2]
        expected = 0.5 * width * (1.0 + np.array([x, -y]) / (distance * np.tan(half_fov)))
        found = np.array([(matte * columns).sum(), (matte * rows).sum()]) / matte.sum()
        assert np.linalg.norm(found - expected) < 1.5, (piece.id, found, expected)
        seen += 1
    assert seen >= 3
    # Materials stay by kind: every piece of the clay sheet is clay.
    materials, _ = decode(channels, header, "CryptoMaterial")
    assert np.allclose(materials["clay"], pieces + walls, atol=1e-6)
