"""Cracks as maps (issue 39): the atlas, the bake, the choice by width on screen, the render."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import ATLAS_ROOT, REPO
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.crack.atlas import Atlas
from pipeline.geometry.crack_maps import bake, bake_values, depth_profile, opening
from pipeline.geometry.mesh_files import load_mesh
from pipeline.geometry.sweep.chain import Chain
from pipeline.geometry.uv_atlas import overlapping_texels, texel_points, transferred_uvs, uv_atlas
from pipeline.scene.loader import load_scene
from pipeline.scene.model import SceneError
from pipeline.stages.cache import StageCache
from pipeline.stages.graph import SceneGraph
from pipeline.stages.lod import BAND, CrackExtent, plan

DATA = REPO / "tests" / "data"


def _v_section(width: float, depth: float, points: int = 12) -> np.ndarray:
    """A V-shaped cross section ``(p, 2)``, counter-clockwise: a cap above the surface (v < 0),
    the opening ``width`` wide at v = 0, the tip ``depth`` deep."""
    half = width / 2
    return np.array([[-half * 1.2, -0.2 * depth], [half * 1.2, -0.2 * depth], [0.0, depth]])


def _straight_chain(width: float, depth: float, length: float = 1.0) -> Chain:
    """A crack along x on the plane z = 0 (outward normal +z)."""
    count = 5
    points = np.stack([np.linspace(0.0, length, count), np.zeros(count), np.zeros(count)], axis=1)
    normals = np.tile([0.0, 0.0, 1.0], (count, 1))
    directions = np.tile([1.0, 0.0, 0.0], (count, 1))
    sections = np.repeat(_v_section(width, depth)[None], count, axis=0)
    return Chain(points, normals, directions, sections)


@pytest.mark.parametrize("width,depth", [(0.02, 0.01), (0.05, 0.03), (0.1, 0.2)])
def test_the_relief_is_the_sections_depth_across_the_crack(width: float, depth: float) -> None:
    chain = _straight_chain(width, depth)
    across = np.linspace(-width, width, 81)
    points = np.stack([np.full_like(across, 0.5), across, np.zeros_like(across)], axis=1)
    height, mask = bake_values(points, [chain], texel=width / 200)
    # The section's binormal is n x d = +y: u is the y coordinate. The V's depth at u: linear
    # from the tip (depth at u = 0) to the opening's edge (0 at |u| = the opening's half width).
    low, high = opening(chain.sections[0], 0.0)
    half = (high - low) / 2
    expected = np.where(np.abs(across) < half, -depth * (1 - np.abs(across) / half), 0.0)
    inside = np.abs(np.abs(across) - half) > width / 50  # away from the antialiased edge
    np.testing.assert_allclose(height[inside], expected[inside], atol=depth * 0.05)
    assert np.all(mask[np.abs(across) < half * 0.9] == 1.0) and np.all(mask[np.abs(across) > half * 1.1] == 0.0)
    assert half == pytest.approx(width / 2)  # the V's sides cross the surface at +-width / 2


def test_a_depth_profile_reads_the_deepest_point_on_each_line() -> None:
    low, high, profile = depth_profile(_v_section(0.2, 0.1), 0.0, samples=5)
    assert low == pytest.approx(-high) and profile[0] == pytest.approx(0.0, abs=1e-12)
    assert profile[2] == pytest.approx(0.1) and profile.max() == pytest.approx(0.1)
    # A section that stays under the surface opens nothing.
    assert opening(_v_section(0.2, 0.1) + [0.0, 1.0], 0.0) == (0.0, 0.0)


@pytest.mark.parametrize("name", ["eight.off", "fandisk.off", "knot1.off"])  # the bunny: 35 s an atlas
def test_an_atlas_has_no_overlaps_and_its_texels_lie_on_the_surface(name: str) -> None:
    mesh = load_mesh(DATA / name).mesh
    atlas = uv_atlas(mesh.vertices, mesh.faces)
    assert np.array_equal(atlas.faces.shape, mesh.faces.shape) and atlas.uvs.min() >= 0 and atlas.uvs.max() <= 1
    assert overlapping_texels(atlas.uvs, atlas.faces, 512) == 0
    texels = texel_points(atlas.uvs, atlas.faces, 512)
    points = texels.points(mesh.vertices[atlas.source], atlas.faces)
    # Each texel's point lies in its face (the atlas maps faces onto the mesh's own), and the
    # charts leave no face of a fair size without texels.
    corners = mesh.vertices[mesh.faces[texels.faces]]
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    assert np.abs(np.einsum("td,td->t", points - corners[:, 0], normal)).max() < 1e-9 * mesh.scale
    areas = mesh.face_areas
    assert np.isin(np.flatnonzero(areas >= np.quantile(areas, 0.75)), texels.faces).mean() > 0.95
    again = uv_atlas(mesh.vertices, mesh.faces)
    assert np.array_equal(again.uvs, atlas.uvs) and np.array_equal(again.source, atlas.source)  # deterministic


def test_the_overlap_check_finds_a_chart_laid_over_another() -> None:
    uvs = np.array([[0.1, 0.1], [0.9, 0.1], [0.1, 0.9], [0.2, 0.2], [0.8, 0.2], [0.2, 0.8]])
    assert overlapping_texels(uvs, np.array([[0, 1, 2], [3, 4, 5]]), 64) > 100
    assert overlapping_texels(uvs[:3], np.array([[0, 1, 2]]), 64) == 0


def test_a_surface_carved_from_the_mesh_takes_the_atlas_of_the_faces_it_lies_on() -> None:
    sphere = trimesh.creation.icosphere(3)
    atlas = uv_atlas(sphere.vertices, sphere.faces)
    corners = transferred_uvs(sphere.vertices, sphere.faces, atlas, sphere.vertices, sphere.faces)
    np.testing.assert_allclose(corners, atlas.uvs[atlas.faces], atol=1e-12)
    # Each face split into three at its centroid: the pieces' corners keep the face's map.
    centre = sphere.vertices[sphere.faces].mean(axis=1)
    vertices = np.concatenate([sphere.vertices, centre])
    c = len(sphere.vertices) + np.arange(len(sphere.faces))
    f = sphere.faces
    split = np.concatenate(
        [np.stack([f[:, 0], f[:, 1], c], 1), np.stack([f[:, 1], f[:, 2], c], 1), np.stack([f[:, 2], f[:, 0], c], 1)]
    )
    corners = transferred_uvs(sphere.vertices, sphere.faces, atlas, vertices, split)
    expected = atlas.uvs[atlas.faces]
    np.testing.assert_allclose(corners[: len(f), :2], expected[:, :2], atol=1e-9)
    np.testing.assert_allclose(corners[: len(f), 2], expected.mean(axis=1), atol=1e-9)


def _ramp(lod: str, **camera) -> tuple:
    scene = load_scene(REPO / "scenes" / "ramp.toml", Atlas(ATLAS_ROOT))
    wall = scene.objects[1]
    wall = dataclasses.replace(wall, cracks=tuple(dataclasses.replace(c, lod=lod) for c in wall.cracks))
    scene = dataclasses.replace(scene, objects=(scene.objects[0], wall, scene.objects[2]))
    if camera:
        keys = tuple(dataclasses.replace(key, **camera) for key in scene.camera.keys)
        scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, keys=keys))
    return scene, SceneGraph(scene, Atlas(ATLAS_ROOT), StageCache(None))


def _polyline(chains, step: float) -> np.ndarray:
    """Points every ``step`` along the chains' surface traces."""
    out = []
    for chain in chains:
        base = chain.points - chain.levels[:, None] * chain.normals
        for a, b in zip(base[:-1], base[1:]):
            count = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
            out.append(a + (b - a) * np.linspace(0.0, 1.0, count + 1)[:, None])
    return np.concatenate(out)


def test_a_map_at_t0_covers_the_grown_skeleton_and_nothing_else() -> None:
    from scipy.spatial import cKDTree

    from pipeline.stages.frames import map_surface

    _, graph = _ramp("maps")
    prepared = graph.prepared(1)
    crack = prepared.cracks[0]
    start, end = crack.timing.start.min(), crack.timing.end_time
    surface = map_surface(prepared, 1024)
    full = crack.chains_at(end + 1.0)
    widest = max(np.ptp(chain.sections[..., 0], axis=1).max() for chain in full)
    reach = widest + 2 * surface.texel
    full_mask = bake(surface.texels, surface.points, full, surface.texel).mask[surface.texels.rows, surface.texels.columns]
    for share in (0.2, 0.4):
        chains = crack.chains_at(start + share * (end - start))
        mask = bake(surface.texels, surface.points, chains, surface.texel).mask[surface.texels.rows, surface.texels.columns]
        grown = cKDTree(_polyline(chains, surface.texel))
        # Every crack texel lies by the grown skeleton, and the grown skeleton is drawn along its length.
        near, _ = grown.query(surface.points[mask > 0.5])
        assert near.max() < reach
        drawn, _ = cKDTree(surface.points[mask > 0.5]).query(_polyline(chains, surface.texel))
        assert np.quantile(drawn, 0.9) < reach
        # Where the full crack will be but the grown one is not yet, no mask.
        later = surface.points[(full_mask > 0.5)]
        gap, _ = grown.query(later)
        assert (gap > 3 * reach).sum() > 20, "the crack grows between these times"
        assert not (mask[(full_mask > 0.5)][gap > 3 * reach] > 0).any()


def test_the_same_crack_gives_the_same_map_bytes() -> None:
    _, graph = _ramp("maps")
    first = graph.object_at(1, 0).maps
    _, again = _ramp("maps")
    second = again.object_at(1, 0).maps
    assert first.heights.tobytes() == second.heights.tobytes() and first.rows.tobytes() == second.rows.tobytes()


def test_a_map_drawn_crack_is_not_carved_and_says_so() -> None:
    _, graph = _ramp("maps")
    wall = graph.object_at(1, 0)
    assert len(wall.crack.faces) == 0 and wall.drawn == ("maps",) and wall.maps.masks.max() == 1.0
    _, carved = _ramp("geometry")
    assert len(carved.object_at(1, 0).crack.faces) > 0 and carved.object_at(1, 0).maps is None


def test_a_camera_change_that_keeps_the_maps_resolution_keeps_the_frame() -> None:
    _, graph = _ramp("maps")
    _, nudged = _ramp("maps", origin=(2.41, -2.6, 2.9))
    _, near = _ramp("maps", origin=(0.5, 0.2, 1.0))
    assert graph.map_resolution(1) == nudged.map_resolution(1) < near.map_resolution(1)
    assert graph.frame_key(1, 0.0) == nudged.frame_key(1, 0.0) != near.frame_key(1, 0.0)


def _extent(widest: float) -> CrackExtent:
    return CrackExtent(np.zeros(3), 0.0, widest)


def _dolly(distances: list[float]):
    """A scene with one auto crack and a camera that moves to ``distances`` frame by frame."""
    scene, _ = _ramp("auto")
    keys = tuple(
        dataclasses.replace(scene.camera.keys[0], time=n / scene.render.fps, origin=(0.0, -d, 0.0), target=(0.0, 0.0, 0.0))
        for n, d in enumerate(distances)
    )
    return dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, keys=keys))


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(0.5, 60.0), min_size=2, max_size=30))
def test_a_monotone_camera_move_switches_a_crack_once_at_most(distances: list[float]) -> None:
    distances = sorted(distances, reverse=True)  # from far to near
    scene = _dolly(distances)
    chosen = plan(scene, {(1, 0): _extent(0.02)}, 0, len(distances) - 1)
    sequence = [chosen[n][(1, 0)] for n in range(len(distances))]
    switches = sum(a != b for a, b in zip(sequence, sequence[1:]))
    assert switches <= 1 and (switches == 0 or sequence[0] == "maps")


def test_inside_the_band_the_choice_holds() -> None:
    scene = _dolly([40.0, 20.0, 10.0, 5.0, 10.0, 5.0, 2.0])
    extent = _extent(0.02)
    from pipeline.stages.lod import pixels_wide

    wide = [pixels_wide(scene, scene.frame_time(n), extent) for n in range(7)]
    chosen = plan(scene, {(1, 0): extent}, 0, 6)
    sequence = [chosen[n][(1, 0)] for n in range(7)]
    lower, upper = scene.render.lod_pixels, BAND * scene.render.lod_pixels
    for n, (how, px) in enumerate(zip(sequence, wide)):
        if px < lower:
            assert how == "maps", (n, px)
        elif px > upper:
            assert how == "geometry", (n, px)
        else:
            assert how == (sequence[n - 1] if n else "geometry"), (n, px)
    assert "maps" in sequence and "geometry" in sequence


@pytest.mark.parametrize(
    "scene,template,lod,field",
    [
        ("shatter", "glass/star", "maps", r"objects\[3\]\.cracks\[0\]\.lod.*pieces"),  # maps and pieces
        ("ramp", "stone/branching", "bump", r"objects\[1\]\.cracks\[0\]\.lod"),  # no such lod
    ],
)
def test_a_lod_that_cannot_be_is_refused(tmp_path: Path, scene: str, template: str, lod: str, field: str) -> None:
    text = (REPO / "scenes" / f"{scene}.toml").read_text()
    path = tmp_path / f"{scene}.toml"
    path.write_text(text.replace(f'template = "{template}"', f'template = "{template}"\nlod = "{lod}"', 1))
    with pytest.raises(SceneError, match=field):
        load_scene(path, Atlas(ATLAS_ROOT))


@pytest.mark.render
def test_a_map_drawn_crack_renders_where_the_carved_one_does(variant: str) -> None:
    """The crack mask (and the Cryptomatte crack name) of the wall's crack drawn as maps covers
    the carved crack's pixels."""
    from pipeline.render.mitsuba_backend import MitsubaRenderer

    masks = {}
    for lod in ("geometry", "maps"):
        scene, graph = _ramp(lod)
        renderer = MitsubaRenderer(scene, ("crack", "cryptomatte"), variant, (240, 135), 16)
        try:
            frame = renderer.render(graph.objects_at(0), 0.0, 3)
        finally:
            renderer.close()
        masks[lod] = frame.layers["crack"][..., 0]
        from pipeline.render.cryptomatte import part_names

        names = part_names(scene)
        wall_crack = frame.layers["cryptomatte"][..., names.index("wall/crack")]
        assert np.allclose(wall_crack + frame.layers["cryptomatte"][..., names.index("ramp/crack")], masks[lod], atol=1e-6)
    carved, mapped = masks["geometry"] > 0.5, masks["maps"] > 0.5
    union = (carved | mapped).sum()
    assert carved.sum() > 30 and (carved & mapped).sum() / union > 0.6
    assert abs(masks["maps"].sum() - masks["geometry"].sum()) < 0.25 * masks["geometry"].sum()


def test_a_camera_move_that_keeps_the_choices_bakes_nothing(tmp_path: Path) -> None:
    """The maps are a stage of their own, keyed without the camera: a second graph with the camera
    nudged finds the first one's maps (and frame) in the cache."""
    cache = StageCache(tmp_path / "cache")
    scene, _ = _ramp("maps")
    SceneGraph(scene, Atlas(ATLAS_ROOT), cache).object_at(1, 0)
    assert cache.stats.misses.get("crack_maps", 0) == 1
    nudged, _ = _ramp("maps", origin=(2.41, -2.6, 2.9))
    again = StageCache(tmp_path / "cache")
    SceneGraph(nudged, Atlas(ATLAS_ROOT), again).object_at(1, 0)
    assert again.stats.misses.get("crack_maps", 0) == 0 and again.stats.misses.get("frame_geometry", 0) == 0
    assert cache.stats.misses.get("uv_atlas", 0) == 1 and again.stats.misses.get("uv_atlas", 0) == 0  # xatlas once
    # A change of the crack's timing makes new maps.
    wall = scene.objects[1]
    later = dataclasses.replace(wall, cracks=(dataclasses.replace(wall.cracks[0], start_time=-1.5),))
    moved = dataclasses.replace(scene, objects=(scene.objects[0], later, scene.objects[2]))
    third = StageCache(tmp_path / "cache")
    SceneGraph(moved, Atlas(ATLAS_ROOT), third).object_at(1, 0)
    assert third.stats.misses.get("crack_maps", 0) == 1


def test_the_frames_header_says_how_each_crack_was_drawn(tmp_path: Path, variant: str) -> None:
    import json

    from pipeline.render.exr import read_exr
    from pipeline.stages.request import RenderRequest
    from pipeline.stages.sequence import render_sequence

    scene, _ = _ramp("auto")
    summary = render_sequence(
        scene, RenderRequest((0, 0), tmp_path / "out", variant, (48, 27), 1), Atlas(ATLAS_ROOT), StageCache(None)
    )
    _, header = read_exr(summary.paths[0])
    assert json.loads(header["crackLod"]) == {"wall.cracks[0]": "maps"}  # 1.9 px wide at the scene's 480 px
    carved, _ = _ramp("geometry")
    plain = render_sequence(
        carved, RenderRequest((0, 0), tmp_path / "plain", variant, (48, 27), 1), Atlas(ATLAS_ROOT), StageCache(None)
    )
    assert "crackLod" not in read_exr(plain.paths[0])[1]


def test_the_courtyard_switches_its_near_cracks_and_keeps_the_far_ones_maps() -> None:
    scene = load_scene(REPO / "scenes" / "courtyard.toml", Atlas(ATLAS_ROOT))
    graph = SceneGraph(scene, Atlas(ATLAS_ROOT), StageCache(None))
    names = {spec.name: index for index, spec in enumerate(scene.objects)}
    first, last = scene.render.frames
    near = [graph.drawn(names["wall_near"], scene.frame_time(n))[0] for n in range(first, last + 1)]
    far = [graph.drawn(names["wall_far"], scene.frame_time(n))[0] for n in range(first, last + 1)]
    assert near[0] == ("maps", "maps") and near[-1] == ("geometry", "geometry")
    assert all(choice == ("maps",) for choice in far)
    for k in range(2):  # each switches once, never back
        column = [choice[k] for choice in near]
        assert sum(a != b for a, b in zip(column, column[1:])) == 1
