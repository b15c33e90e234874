"""Cracks on objects end to end (paper, Section 3): map, sweep, carve, with face provenance."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import manifold3d
import numpy as np
import pytest
import trimesh
from conftest import ATLAS_ROOT, REPO
from helpers.cli import run_crackle
from helpers.meshes import icosphere, solid_of, torus
from helpers.templates import STRESS_TEMPLATES, unrolled
from hypothesis import given, settings
from hypothesis import strategies as st

import pipeline.geometry.cutter.volume as cutter_volume
import pipeline.geometry.sweep.clearance as sweep_clearance
import pipeline.geometry.sweep.swept as sweep_swept
from pipeline.crack.atlas import Atlas, crack_template
from pipeline.errors import MeshError
from pipeline.geometry.carrier import carrier_surface, gaps_along_normals
from pipeline.geometry.carve import CarveError, carve, cutter_solid, object_solid
from pipeline.geometry.cutter.solid import CarvingVolume
from pipeline.geometry.cutter.volume import joined_volume
from pipeline.geometry.mesh_files import boundary_loops, cap_holes, load_mesh, ply_bytes, stitch_seams, write_mesh
from pipeline.geometry.skeleton import SurfacePoint, anchor_at, map_pattern
from pipeline.geometry.solid_check import crossing_pairs, winding_numbers
from pipeline.geometry.surface import SurfaceMesh, signed_volume
from pipeline.geometry.sweep.chain import Chain
from pipeline.geometry.sweep.clearance import on_object
from pipeline.geometry.sweep.cuts import ROLL_CUT, segment_rolls
from pipeline.geometry.sweep.sections import surface_clearance
from pipeline.geometry.sweep.swept import swept_chains
from pipeline.geometry.sweep.tubes import chain_tube, tube_mesh
from pipeline.geometry.weld import WELD_TOLERANCE, weld_report
from pipeline.scene.model import CrackSpec
from pipeline.stages.cracking import DEFAULT_SCALE, crack_mesh, crack_object, resolve_anchor


def load_template(atlas: Atlas, key: str, seed: int | None):
    return crack_template(atlas, key, None, seed)


DATA = REPO / "tests" / "data"
CLOSED_MESHES = ["cube", "eight", "knot1", "fandisk", "bunny00"]
ONE_PER_MATERIAL = ["glass/star", "ice/impact", "stone/branching", "wood/grain", "clay/network", "metal/fatigue"]


def three_anchors(mesh: SurfaceMesh) -> list[np.ndarray]:
    """Surface points far apart: the highest vertex, the lowest, and one at the +x extreme."""
    v = mesh.vertices
    return [v[np.argmax(v[:, 2])], v[np.argmin(v[:, 2])], v[np.argmax(v[:, 0])]]


def assert_valid_crack(mesh: SurfaceMesh, result) -> None:
    cracked = result.cracked
    assert cracked.is_watertight()
    solid = manifold3d.Manifold(
        manifold3d.Mesh64(np.array(cracked.vertices, order="C"), np.array(cracked.faces, dtype=np.uint64, order="C"))
    )
    assert solid.status() == manifold3d.Error.NoError
    volume_in = signed_volume(mesh.vertices, mesh.faces)
    assert signed_volume(cracked.vertices, cracked.faces) == pytest.approx(cracked.volume, rel=1e-6)
    assert cracked.volume < volume_in
    assert cracked.volume > volume_in - result.volume.volume()
    assert cracked.crack.any() and (~cracked.crack).any()


@pytest.fixture(scope="module")
def meshes() -> dict[str, SurfaceMesh]:
    return {name: load_mesh(DATA / f"{name}.off").mesh for name in CLOSED_MESHES}


@pytest.mark.parametrize("mesh_name", CLOSED_MESHES)
@pytest.mark.parametrize("key", ONE_PER_MATERIAL)
def test_every_closed_mesh_carves_with_every_material_at_two_of_three_anchors(
    meshes: dict[str, SurfaceMesh], shipped_templates: dict, mesh_name: str, key: str
) -> None:
    """Each material at two of the mesh's three far-apart anchors, the one left out turning with
    the material: every mesh still meets every anchor (at a third less of the suite's time)."""
    mesh = meshes[mesh_name]
    left_out = ONE_PER_MATERIAL.index(key) % 3
    for k, point in enumerate(three_anchors(mesh)):
        if k == left_out:
            continue
        toward = np.array([[1.0, 0.2, 0.1], [0.3, 1.0, 0.0], [0.0, 0.4, 1.0]][k])
        result = crack_mesh(mesh, shipped_templates[key], anchor_at(mesh, point), toward, DEFAULT_SCALE * mesh.scale)
        assert_valid_crack(mesh, result)


def test_thin_glass_cracks_carve_cleanly(meshes: dict[str, SurfaceMesh], shipped_templates: dict) -> None:
    mesh = meshes["cube"]
    template = shipped_templates["glass/star"]
    result = crack_mesh(mesh, template, anchor_at(mesh, [0.0, 0.0, 1.0]), np.array([1.0, 0, 0]), 0.8)
    assert_valid_crack(mesh, result)
    # The blade's thickness (its area over its height), not its extent across: a leaned blade
    # (roll) reaches across by its depth times the lean's tangent.
    thickness = max(abs(c.signed_area()) / np.ptp(c.polyline()[:, 1]) for p in template.profiles for c in p.curves) * 0.8
    assert thickness < 1e-4 * mesh.scale
    assert result.cracked.crack.sum() > 1000


def test_the_open_mesh_fails_clearly_and_repairs(shipped_templates: dict) -> None:
    path = DATA / "elephant-with-holes.off"
    with pytest.raises(MeshError, match=r"elephant-with-holes.off: the mesh is not watertight: \d+ boundary edges in \d+ hole"):
        load_mesh(path)
    loaded = load_mesh(path, repair=True)
    assert loaded.holes > 0 and loaded.capped_faces.any()
    assert loaded.mesh.boundary_edge_count == 0
    mesh = loaded.mesh
    result = crack_mesh(mesh, shipped_templates["stone/branching"], anchor_at(mesh, mesh.vertices[0]), np.array([1.0, 0, 0]), 0.2)
    assert_valid_crack(mesh, result)


def test_the_repaired_elephant_is_weld_safe_and_its_cracks_too(shipped_templates: dict) -> None:
    """Its holes' rims pass through 65 points twice (two vertices on one spot, a figure eight):
    capped as one loop each, those points stayed apart on one spot, 65 close groups that a weld
    pinched into 65 edges of four faces, and the carved elephant kept 61 of them."""
    loaded = load_mesh(DATA / "elephant-with-holes.off", repair=True)
    mesh = loaded.mesh
    assert loaded.stitched == 65
    assert weld_report(mesh.vertices, mesh.faces, WELD_TOLERANCE * mesh.scale).safe
    result = crack_mesh(mesh, shipped_templates["stone/branching"], anchor_at(mesh, mesh.vertices[0]), np.array([1.0, 0, 0]), 0.2)
    assert_valid_crack(mesh, result)
    assert_weld_safe(mesh, result)


def figure_eight_box(split: bool) -> tuple[np.ndarray, np.ndarray, int]:
    """A subdivided box without two faces that share only one vertex: one rim through that vertex
    twice; with ``split``, one of the faces round it refers to a copy of it on the same spot."""
    box = trimesh.creation.box().subdivide()
    vertices, faces = np.asarray(box.vertices, dtype=np.float64), np.asarray(box.faces, dtype=np.int64)
    corner = int(np.argmax(np.bincount(faces.ravel()) == 6))  # a vertex with six faces round it
    around = np.flatnonzero((faces == corner).any(axis=1))
    shared = [(f, g) for f in around for g in around if f < g and len(set(faces[f].tolist()) & set(faces[g].tolist())) == 1]
    first, second = shared[0]
    kept = np.delete(np.arange(len(faces)), [first, second])
    if split:
        vertices = np.vstack([vertices, vertices[corner]])
        # The faces on one side of the pinch take the copy (those that share an edge with ``first``'s side).
        side = [f for f in around if f not in (first, second) and len(set(faces[f].tolist()) & set(faces[first].tolist())) == 2]
        for f in side:
            faces[f][faces[f] == corner] = len(vertices) - 1
    return vertices, faces[kept], corner


@pytest.mark.parametrize("split", [False, True])
def test_a_rim_through_one_point_twice_is_capped_as_two_loops(split: bool) -> None:
    vertices, faces, corner = figure_eight_box(split)
    stitched_vertices, stitched_faces, stitched = stitch_seams(SurfaceMesh(vertices, faces), 1e-9)
    assert stitched == (1 if split else 0)
    loops = boundary_loops(stitched_faces)
    assert sorted(len(loop) for loop in loops) == [3, 3]
    closed_vertices, closed_faces, capped, holes = cap_holes(stitched_vertices, stitched_faces)
    assert holes == 2
    closed = SurfaceMesh(closed_vertices, closed_faces)
    assert closed.boundary_edge_count == 0
    assert weld_report(closed.vertices, closed.faces, 1e-7 * closed.scale).safe
    # The pinch point is a manifold point: the far edges of its faces make one loop round it.
    point = int(np.flatnonzero(np.all(closed.vertices == vertices[corner], axis=1))[0])
    link = [tuple(int(v) for v in face if v != point) for face in closed.faces if point in face]
    assert len(link) == 4 + 2 * 2 and all(count == 2 for count in np.bincount(np.ravel(link)) if count)  # 2 fan faces a loop
    reached, frontier = {link[0][0]}, [link[0][0]]
    while frontier:
        here = frontier.pop()
        for edge in link:
            for there in edge:
                if here in edge and there not in reached:
                    reached.add(there)
                    frontier.append(there)
    assert len(reached) == len(link)


def test_coincident_rims_running_the_same_way_are_not_stitched() -> None:
    """Two copies of one open box: merging their rims would run each rim edge the same way twice."""
    box = trimesh.creation.box()
    vertices, faces = np.asarray(box.vertices, dtype=np.float64), np.asarray(box.faces, dtype=np.int64)[2:]
    twice_vertices, twice_faces = np.vstack([vertices, vertices]), np.vstack([faces, faces + len(vertices)])
    out_vertices, out_faces, stitched = stitch_seams(SurfaceMesh(twice_vertices, twice_faces), 1e-9)
    assert stitched == 0 and np.array_equal(out_faces, twice_faces) and np.array_equal(out_vertices, twice_vertices)


def test_cap_holes_closes_a_box_with_a_missing_face() -> None:
    box = trimesh.creation.box()
    faces = np.asarray(box.faces)[2:]
    assert len(boundary_loops(faces)) == 1
    vertices, capped_faces, capped, holes = cap_holes(np.asarray(box.vertices), faces)
    assert holes == 1 and capped.sum() == len(boundary_loops(faces)[0])
    assert SurfaceMesh(vertices, capped_faces).boundary_edge_count == 0
    assert 0.8 < signed_volume(vertices, capped_faces) <= 1.0 + 1e-12  # the fan spans the hole, outward


def test_an_inside_out_mesh_is_turned_and_reported(tmp_path: Path) -> None:
    box = trimesh.creation.box()
    path = tmp_path / "inside_out.ply"
    write_mesh(path, np.asarray(box.vertices), np.asarray(box.faces)[:, ::-1])
    loaded = load_mesh(path)
    assert loaded.flipped and signed_volume(loaded.mesh.vertices, loaded.mesh.faces) > 0
    result = crack_object(
        path, CrackSpec("stone/branching", None, at=(0.0, 0.0, 0.5), ray=None, toward=(1.0, 0, 0)), Atlas(ATLAS_ROOT)
    )
    assert any("inside out" in notice for notice in result.notices)


def write_off(path: Path, vertices: list, faces: list) -> Path:
    lines = (
        ["OFF", f"{len(vertices)} {len(faces)} 0"]
        + [" ".join(map(str, v)) for v in vertices]
        + [f"3 {a} {b} {c}" for a, b, c in faces]
    )
    path.write_text("\n".join(lines) + "\n")
    return path


TETRA_FACES = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]


@pytest.mark.parametrize(
    "vertices,faces,message",
    [
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, "nan"]], TETRA_FACES, "NaN or infinite"),
        ([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 0, 1]], TETRA_FACES, "degenerate face"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], TETRA_FACES[:3], "not watertight: 3 boundary edges"),
        # issue 10: one face wound the wrong way; a closed mesh that encloses nothing
        (
            [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
            TETRA_FACES[:3] + [[0, 2, 3]],
            r"1 face\(s\) are wound against their neighbours \(first: face 3",
        ),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 1]], "the mesh encloses no volume"),
    ],
)
def test_bad_meshes_are_rejected(tmp_path: Path, vertices: list, faces: list, message: str) -> None:
    path = write_off(tmp_path / "bad.off", vertices, faces)
    with pytest.raises(MeshError, match=rf"bad.off: .*{message}"):
        load_mesh(path)


def test_unreadable_and_unknown_mesh_files(tmp_path: Path) -> None:
    with pytest.raises(MeshError, match="no such file"):
        load_mesh(tmp_path / "missing.off")
    with pytest.raises(MeshError, match="unknown mesh format"):
        load_mesh(tmp_path / "mesh.xyz")
    broken = tmp_path / "broken.off"
    broken.write_text("OFF\n3 1 0\n0 0 0\n")
    with pytest.raises(MeshError, match="broken.off: "):
        load_mesh(broken)
    empty = tmp_path / "empty.off"
    empty.write_text("OFF\n0 0 0\n")
    with pytest.raises(MeshError, match="empty.off: "):
        load_mesh(empty)


def test_anchor_and_template_errors(meshes: dict[str, SurfaceMesh]) -> None:
    mesh = meshes["cube"]
    with pytest.raises(MeshError, match="exactly one anchor"):
        resolve_anchor(mesh, None, None)
    with pytest.raises(MeshError, match="exactly one anchor"):
        resolve_anchor(mesh, np.zeros(3), np.zeros(6))
    hit = resolve_anchor(mesh, None, np.array([0.1, 0.2, 5.0, 0, 0, -1.0]))
    np.testing.assert_allclose(hit.position(mesh), [0.1, 0.2, 1.0], atol=1e-12)
    atlas = Atlas(ATLAS_ROOT)
    varied = load_template(atlas, "stone/branching", seed=99)
    assert varied.pattern != atlas.load("stone/branching").pattern
    assert load_template(atlas, "stone/branching", seed=99).pattern == varied.pattern


def test_an_empty_pattern_is_an_error(meshes: dict[str, SurfaceMesh], shipped_templates: dict) -> None:
    from pipeline.crack.pattern import CrackPattern
    from pipeline.crack.template import CrackTemplate, NodeProfiles

    lonely = CrackPattern(1, ())
    template = CrackTemplate(
        "lonely", "stone", lonely, (NodeProfiles(lonely.ways(0), (shipped_templates["stone/branching"].profiles[0].curves[0],)),)
    )
    mesh = meshes["cube"]
    with pytest.raises(MeshError, match="has no arcs"):
        crack_mesh(mesh, template, anchor_at(mesh, [0, 0, 1.0]), np.array([1.0, 0, 0]), 1.0)
    from pipeline.errors import CrackSetupError
    from pipeline.stages import cracking

    spec = CrackSpec("stone/lonely", None, at=(0.0, 0.0, 1.0), ray=None, toward=(1.0, 0.0, 0.0))
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(cracking, "crack_template", lambda *arguments: template)
        with pytest.raises(CrackSetupError, match="has no arcs") as raised:
            cracking.prepare_crack(mesh, spec, Atlas(ATLAS_ROOT))
    assert raised.value.field == "template"


def test_invalid_cutters_are_refused(meshes: dict[str, SurfaceMesh]) -> None:
    mesh = meshes["cube"]
    open_tube = (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), np.array([[0, 1, 2]]))
    with pytest.raises(CarveError, match="the carving volume is not a valid solid"):
        carve(mesh, CarvingVolume(open_tube[0], open_tube[1], np.zeros(1, dtype=np.int64), (), 0))
    closed = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    with pytest.raises(CarveError, match="the object mesh is not a valid solid"):
        carve(
            SurfaceMesh(*open_tube),
            CarvingVolume(np.asarray(closed.vertices), np.asarray(closed.faces), np.zeros(12, dtype=np.int64), (), 0),
        )
    # A solid of two meshes: its faces carry two run ids, and neither is the object's surface alone.
    cutter = CarvingVolume(np.asarray(closed.vertices), np.asarray(closed.faces), np.zeros(12, dtype=np.int64), (), 0)
    joined = object_solid(mesh) + cutter_solid(replace(cutter, vertices=cutter.vertices + 2.0))
    with pytest.raises(CarveError, match="has 2 runs of faces.*object_solid"):
        carve(mesh, cutter, solid=joined)


SURFACES = {"sphere": icosphere(), "torus": torus()}


@settings(max_examples=12, deadline=None)
@given(
    surface=st.sampled_from(sorted(SURFACES)),
    key=st.sampled_from(ONE_PER_MATERIAL),
    face=st.integers(0, 10_000),
    heading=st.floats(0.0, 6.28),
    seed=st.integers(0, 1000),
)
def test_random_cracks_on_a_sphere_and_a_torus_are_manifold(surface: str, key: str, face: int, heading: float, seed: int) -> None:
    mesh = SURFACES[surface]
    face = face % len(mesh.faces)
    template = load_template(Atlas(ATLAS_ROOT), key, seed)
    anchor = SurfacePoint(face, np.array([0.3, 0.3, 0.4]))
    normal = mesh.face_normals[face]
    helper = np.array([1.0, 0, 0]) if abs(normal[0]) < 0.9 else np.array([0, 1.0, 0])
    first = np.cross(normal, helper)
    first /= np.linalg.norm(first)
    toward = np.cos(heading) * first + np.sin(heading) * np.cross(normal, first)
    result = crack_mesh(mesh, template, anchor, toward, 0.3 * mesh.scale)
    assert_valid_crack(mesh, result)


def weld_slack(mesh: SurfaceMesh, cutter_vertices: np.ndarray, cutter_faces: np.ndarray) -> float:
    """How far the carved volume may be from object ∩ cutter once the output is made weld-safe:
    every point moves less than the weld distance, so the volume changes by less than that
    distance times the moved surface, which lies on the cutter's (measured: at most 0.12 of it)."""
    corners = np.asarray(cutter_vertices)[np.asarray(cutter_faces)]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1).sum()
    return WELD_TOLERANCE * mesh.scale * float(area) + 1e-12 * mesh.scale**3


def assert_carves_exactly(mesh: SurfaceMesh, result, samples: int = 600, seed: int = 0) -> None:
    """The carving volume is valid by the independent check, the volume removed is the volume of
    object ∩ cutter (by manifold3d, to 1e-6), and that volume agrees with a Monte Carlo estimate by
    generalized winding numbers (no Boolean engine: within 4 standard errors)."""
    volume = result.volume
    report = crossing_pairs(volume.vertices, volume.faces, volume.parts)
    assert report.valid, report.summary()
    removed = signed_volume(mesh.vertices, mesh.faces) - result.cracked.volume
    common = (solid_of(mesh.vertices, mesh.faces) ^ solid_of(volume.vertices, volume.faces)).volume()
    assert removed == pytest.approx(common, rel=1e-6, abs=weld_slack(mesh, volume.vertices, volume.faces))
    rng = np.random.default_rng(seed)
    low, high = volume.vertices.min(axis=0), volume.vertices.max(axis=0)
    points = rng.uniform(low, high, size=(samples, 3))
    inside = (winding_numbers(volume.vertices, volume.faces, points) > 0.5) & (
        winding_numbers(mesh.vertices, mesh.faces, points) > 0.5
    )
    box = float(np.prod(high - low))
    share = inside.mean()
    error = box * max(np.sqrt(share * (1 - share) / samples), 1.0 / samples)
    assert abs(share * box - common) <= 4 * error + 1e-12


# Meshes small enough for the winding-number truth inside a property test (the bunny has its own test).
PROPERTY_MESHES = {"sphere": icosphere(), "torus": torus(), "cube": None, "eight": None, "knot1": None, "fandisk": None}


def property_mesh(name: str) -> SurfaceMesh:
    if PROPERTY_MESHES[name] is None:
        PROPERTY_MESHES[name] = load_mesh(DATA / f"{name}.off").mesh
    return PROPERTY_MESHES[name]


#: Thin deep sections over the sharp creases of CAD meshes (glass/star's blades are about 300
#: times deeper than wide), at the top anchor. They used to cross themselves (glass/star: 115
#: crossing pairs on the cube, 53 on the eight, 193 on knot1, 9 on the fandisk): the profile
#: resampling cut the rectangle's corners into 1-degree slivers, cut pieces kept frames carried
#: over the turn, the walk left zero-length pieces round the cube's corner and junction trims
#: compared skeleton points, not spines. Two of them run here (each takes 15-30 s on two cores).
CREASED_CASES = [("cube", "glass/star"), ("knot1", "glass/star")]
#: The property runs on every property mesh, creased ones too, with every template but glass/pan.
#: (clay/mud on creased meshes was left out while the check found one crossing pair in a junction
#: union of the eight: a sliver that missed a face by 2.9e-9 in exact arithmetic, see
#: test_solid_check.py's near-miss case.)
#: glass/pan (the pan glass's 6,670-node star, ~30 s a carve) is measured by its scene, not sampled here.
PROPERTY_CASES = sorted(
    (name, key) for name in PROPERTY_MESHES for key in Atlas(ATLAS_ROOT).keys() if key not in STRESS_TEMPLATES
)


# Derandomized: the same examples on every run, so CI is repeatable (random exploration happens
# when a developer runs hypothesis with --hypothesis-seed).
@settings(max_examples=3, deadline=None)
@given(
    case=st.sampled_from(PROPERTY_CASES),
    vertex=st.integers(0, 100_000),
    heading=st.floats(0.0, 6.28),
    seed=st.one_of(st.none(), st.integers(0, 1000)),
    scale=st.floats(0.1, 0.2),
)
def test_carving_volumes_are_valid_and_remove_exactly_object_and_cutter(
    case: tuple[str, str], vertex: int, heading: float, seed: int | None, scale: float
) -> None:
    name, key = case
    mesh = property_mesh(name)
    template = load_template(Atlas(ATLAS_ROOT), key, seed)
    point = mesh.vertices[vertex % len(mesh.vertices)]
    toward = np.array([np.cos(heading), np.sin(heading), 0.3])
    result = crack_mesh(mesh, template, anchor_at(mesh, point), toward, scale * mesh.scale)
    assert_valid_crack(mesh, result)
    assert_carves_exactly(mesh, result)


def creased_crack(case: tuple[str, str], templates: dict):
    name, key = case
    mesh = property_mesh(name)
    top = mesh.vertices[np.argmax(mesh.vertices[:, 2])]
    return crack_mesh(mesh, templates[key], anchor_at(mesh, top), np.array([1.0, 0.2, 0.1]), DEFAULT_SCALE * mesh.scale)


def assert_weld_safe(mesh: SurfaceMesh, result) -> None:
    """Issue 10, section 5: no zero-area face, no two points an importer's weld would merge, and
    crackle's output is crackle's valid input."""
    cracked = result.cracked
    weld = weld_report(cracked.vertices, cracked.faces, WELD_TOLERANCE * mesh.scale)
    assert weld.safe and weld.non_manifold_edges == weld.open_edges == 0, weld
    SurfaceMesh(cracked.vertices, cracked.faces)


#: (mesh, template, anchor: one of three_anchors' or "top", scale share of the diagonal). Before the
#: output was made weld-safe each had tens to thousands of zero-area faces and close groups (the
#: fandisk with glass/star 2,070 and 1,321, 97 edges pinched by a weld); the last four are the
#: cases the first version of the pass left one to four faces or points in; the camel's (the mesh of
#: the issue) kept one face of area 0.17 that no flip or collapse could take (see weld._lift).
WELD_CASES = [
    ("fandisk", "glass/star", "top", 0.25),
    ("eight", "glass/star", "top", 0.25),
    ("knot1", "clay/network", "top", 0.25),
    ("fandisk", "glass/star", 2, DEFAULT_SCALE),
    ("fandisk", "clay/mud", 0, DEFAULT_SCALE),
    ("fandisk", "metal/fatigue", 1, DEFAULT_SCALE),
    ("cube", "glass/star", "thin", 0.8 / np.sqrt(12)),
    ("camel", "glass/star", 0, DEFAULT_SCALE),
]


@pytest.mark.parametrize("case", WELD_CASES, ids=lambda c: f"{c[0]}-{c[1]}-{c[2]}")
def test_carved_outputs_are_weld_safe(meshes: dict[str, SurfaceMesh], shipped_templates: dict, case) -> None:
    name, key, anchor, scale = case
    mesh = meshes[name] if name in meshes else load_mesh(DATA / f"{name}.off").mesh
    if anchor == "top":
        point, toward = mesh.vertices[np.argmax(mesh.vertices[:, 2])], np.array([1.0, 0.2, 0.0])
    elif anchor == "thin":
        point, toward = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    else:
        point = three_anchors(mesh)[anchor]
        toward = np.array([[1.0, 0.2, 0.1], [0.3, 1.0, 0.0], [0.0, 0.4, 1.0]][anchor])
    result = crack_mesh(mesh, shipped_templates[key], anchor_at(mesh, point), toward, scale * mesh.scale)
    assert_valid_crack(mesh, result)
    assert_weld_safe(mesh, result)


def test_a_node_on_a_tip_gives_no_coincident_sheets(meshes: dict[str, SurfaceMesh], shipped_templates: dict) -> None:
    """The bunny's lowest vertex with wood/cap: once resampled, one chain's first normal (the node's)
    was 111 degrees off its second and another's 109, their tubes twisted into themselves (177 and 33
    crossing triangle pairs); manifold3d's union of the node's pieces then held a pocket of winding
    -1 under two coincident sheets of one orientation, which a weld pinched at 30 groups of points
    (61 edges)."""
    mesh = meshes["bunny00"]
    point = three_anchors(mesh)[1]
    result = crack_mesh(
        mesh, shipped_templates["wood/cap"], anchor_at(mesh, point), np.array([0.3, 1.0, 0.0]), DEFAULT_SCALE * mesh.scale
    )
    for chain in result.volume.chains:
        tube = tube_mesh(chain)
        assert len(crossing_pairs(tube.vertices, tube.faces).pairs) == 0
    assert_valid_crack(mesh, result)
    assert_weld_safe(mesh, result)


def test_no_frame_is_set_back_through_a_strip(
    meshes: dict[str, SurfaceMesh], shipped_templates: dict, monkeypatch: pytest.MonkeyPatch
) -> None:
    """glass/star at the bunny's lowest vertex (its tail): steady_frames sets thin blades' frames
    back onto the normal in one step, 90 degrees and more, and the strips over those steps crossed
    themselves. Swept now, no segment of any chain rolls more than ROLL_CUT, and the pieces that
    meet where a frame was set back have tubes that do not cross; without the cut the set-backs are
    there and their tubes cross."""
    mesh = meshes["bunny00"]
    template = unrolled(shipped_templates["glass/star"])
    scale = DEFAULT_SCALE * mesh.scale
    skeleton = map_pattern(mesh, template.pattern, anchor_at(mesh, three_anchors(mesh)[1]), np.array([0.3, 1.0, 0.0]), scale)

    def rolled_ends(chain: Chain) -> np.ndarray:
        return chain.points[np.flatnonzero(np.abs(segment_rolls(chain)) > ROLL_CUT) + 1]

    chains, _, _ = swept_chains(skeleton, template, scale)
    assert all(len(rolled_ends(chain)) == 0 for chain in chains)
    monkeypatch.setattr(sweep_swept, "split_at_rolls", lambda chain, first_key: [chain])
    uncut, _, _ = swept_chains(skeleton, template, scale)
    setbacks = [(chain, rolled_ends(chain)) for chain in uncut if len(rolled_ends(chain))]
    assert setbacks, "the tail's chains no longer set a frame back: pick a case that does"
    assert any(len(crossing_pairs(*chain_tube(chain)).pairs) for chain, _ in setbacks)
    sites = np.concatenate([points for _, points in setbacks])
    # Each set-back is a cut: the end of one piece (and the start of the next, unless it was the
    # chain's last segment).
    ends = np.concatenate([chain.points[[0, -1]] for chain in chains])
    near = np.linalg.norm(sites[:, None] - ends[None], axis=2) < 1e-12 * mesh.scale
    assert near.any(axis=1).all()
    met = [chain for k, chain in enumerate(chains) if near[:, 2 * k : 2 * k + 2].any()]
    for chain in met:
        assert len(crossing_pairs(*chain_tube(chain)).pairs) == 0


def test_a_tube_that_folds_at_the_bunnys_tail_is_swept_as_hulls(
    meshes: dict[str, SurfaceMesh], shipped_templates: dict, monkeypatch: pytest.MonkeyPatch
) -> None:
    """glass/star at the bunny's tail: one chain's tube folded (5 crossing triangle pairs in the
    carving volume, the last of the tail's). Swept as the union of its steps' hulls, the carving
    volume has no crossing at all; built as its tube, it crosses itself there."""
    mesh = meshes["bunny00"]
    template = unrolled(shipped_templates["glass/star"])
    scale = DEFAULT_SCALE * mesh.scale
    skeleton = map_pattern(mesh, template.pattern, anchor_at(mesh, three_anchors(mesh)[1]), np.array([0.3, 1.0, 0.0]), scale)
    chains, _, _ = swept_chains(skeleton, template, scale)
    assert cutter_volume.folding_chains(chains), "no tube folds at the tail now: pick a case where one does"
    volume = joined_volume(chains)
    assert volume.hulled == len(cutter_volume.folding_chains(chains))
    assert crossing_pairs(volume.vertices, volume.faces, volume.parts).valid
    monkeypatch.setattr(cutter_volume, "folding_chains", lambda chains, cache=None: set())
    as_tubes = joined_volume(chains)
    assert not crossing_pairs(as_tubes.vertices, as_tubes.faces, as_tubes.parts).valid


def test_a_cracked_glass_cube_cracks_again(shipped_templates: dict) -> None:
    """Before the output was made weld-safe, the glass/star cube had 2,209 zero-area faces and 1,255
    groups of points closer than 1e-7 of its size: crackle refused its own output as input."""
    cube = load_mesh(DATA / "cube.off").mesh
    first = crack_mesh(
        cube, shipped_templates["glass/star"], anchor_at(cube, [0.3, 0.2, 1.0]), np.array([1.0, 0.2, 0.0]), 0.25 * cube.scale
    )
    assert_valid_crack(cube, first)
    assert_weld_safe(cube, first)
    cracked = SurfaceMesh(first.cracked.vertices, first.cracked.faces)
    second = crack_mesh(
        cracked,
        shipped_templates["stone/branching"],
        anchor_at(cracked, [0.2, -1.0, -0.3]),
        np.array([0.0, 0.0, 1.0]),
        0.25 * cube.scale,
    )
    assert_valid_crack(cracked, second)
    assert second.cracked.volume < first.cracked.volume


@pytest.mark.parametrize("case", CREASED_CASES)
def test_thin_sections_over_creases_do_not_cross(case: tuple[str, str], shipped_templates: dict) -> None:
    volume = creased_crack(case, shipped_templates).volume
    report = crossing_pairs(volume.vertices, volume.faces, volume.parts)
    assert report.valid, report.summary()


def test_a_crack_wound_round_a_leg_does_not_cross_itself(shipped_templates: dict) -> None:
    """clay/network at the camel's lowest vertex (a hoof) winds round the leg and comes back
    beside its own path: one chain's tube crossed itself in 122 triangle pairs (269 in the whole
    volume). Cut where it returns, the passes are united like any two tubes that come close."""
    mesh = load_mesh(DATA / "camel.off").mesh
    point = three_anchors(mesh)[1]
    result = crack_mesh(
        mesh, shipped_templates["clay/network"], anchor_at(mesh, point), np.array([0.3, 1.0, 0.0]), DEFAULT_SCALE * mesh.scale
    )
    volume = result.volume
    report = crossing_pairs(volume.vertices, volume.faces, volume.parts)
    assert report.valid, report.summary()
    assert_valid_crack(mesh, result)
    assert_carves_exactly(mesh, result)


@pytest.mark.parametrize("case", [("fandisk", "glass/star"), ("eight", "clay/mud")])
def test_slivers_that_touch_a_face_are_not_crossings(case: tuple[str, str], shipped_templates: dict) -> None:
    """The fandisk with glass/star and the eight with clay/mud were known to cross (one and two
    pairs inside junction unions, a strict xfail): each pair was a sliver whose corner sat within
    the check's tolerance of the other face's plane, at the end of an edge nearly in that plane,
    and taking it as on the plane stretched its interval past the other's. In exact arithmetic
    none of them meet (the fandisk's are 2.9e-9 apart)."""
    volume = creased_crack(case, shipped_templates).volume
    assert crossing_pairs(volume.vertices, volume.faces, volume.parts).valid


def opened_share(result) -> float:
    """Crack rim length over twice the skeleton length: 1 where the crack opens the surface
    along all its length on both sides (a junction's corners make it a little less)."""
    length = sum(float(np.linalg.norm(np.diff(arc.points, axis=0), axis=1).sum()) for arc in result.skeleton.arcs)
    return result.cracked.rim_length() / (2 * length)


@pytest.mark.parametrize("key", ["stone/branching", "ice/impact", "wood/grain", "metal/fatigue"])
def test_cracks_open_the_bunny_along_their_length(meshes: dict[str, SurfaceMesh], shipped_templates: dict, key: str) -> None:
    mesh = meshes["bunny00"]
    top = mesh.vertices[np.argmax(mesh.vertices[:, 2])]
    result = crack_mesh(mesh, shipped_templates[key], anchor_at(mesh, top), np.array([1.0, 0.2, 0.1]), DEFAULT_SCALE * mesh.scale)
    # The rim measure: on a flat slab the same templates give 0.93-1.00 (junction corners and
    # tips are not rim), on the bunny 0.93-1.00 since lids are raised for resampled segments.
    assert opened_share(result) > 0.9
    assert result.opened_share() == 1.0  # open along every tube
    assert crossing_pairs(result.volume.vertices, result.volume.faces, result.volume.parts).valid
    carried = crack_mesh(
        mesh, shipped_templates[key], anchor_at(mesh, top), np.array([1.0, 0.2, 0.1]), DEFAULT_SCALE * mesh.scale, carrier=True
    )
    # Mapped on the carrier, the crack still breaks the object's surface: before the gaps were
    # measured down each final normal, metal/fatigue opened 0.965 of its length and wood/grain 0.953.
    assert carried.opened_share() >= 0.99
    assert opened_share(carried) > 0.85  # the skeleton lies on the carrier, longer than the rim
    assert crossing_pairs(carried.volume.vertices, carried.volume.faces, carried.volume.parts).valid


#: Issue 9's sphere (r = 0.5, 20,480 triangles) and the bunny.
OPENED_MESHES: dict[str, SurfaceMesh | None] = {"sphere": None, "bunny00": None}


def opened_mesh(name: str) -> SurfaceMesh:
    if OPENED_MESHES[name] is None:
        if name == "sphere":
            ball = trimesh.creation.icosphere(subdivisions=5, radius=0.5)
            OPENED_MESHES[name] = SurfaceMesh(ball.vertices, ball.faces)
        else:
            OPENED_MESHES[name] = load_mesh(DATA / f"{name}.off").mesh
    return OPENED_MESHES[name]


#: The bench (``bench_carve.py opened``) runs every template at the top of both, with and
#: without the carrier; this samples anchors and headings. The costliest templates (glass/pan,
#: ice/shatter and clay/mud: 20-150 s a carve on the bunny) are left to the bench.
OPENED_TEMPLATES = sorted(set(Atlas(ATLAS_ROOT).keys()) - {"glass/pan", "ice/shatter", "clay/mud"})


@settings(max_examples=6, deadline=None)
@given(
    name=st.sampled_from(sorted(OPENED_MESHES)),
    key=st.sampled_from(OPENED_TEMPLATES),
    carrier=st.booleans(),
    vertex=st.integers(0, 100_000),
    heading=st.floats(0.0, 6.28),
)
def test_cracks_break_the_surface_along_their_whole_length(
    name: str, key: str, carrier: bool, vertex: int, heading: float
) -> None:
    mesh = opened_mesh(name)
    template = load_template(Atlas(ATLAS_ROOT), key, None)
    point = mesh.vertices[vertex % len(mesh.vertices)]
    toward = np.array([np.cos(heading), np.sin(heading), 0.3])
    result = crack_mesh(mesh, template, anchor_at(mesh, point), toward, DEFAULT_SCALE * mesh.scale, carrier=carrier)
    assert result.opened_share() >= 0.95


def bumpy_sphere() -> SurfaceMesh:
    ball = trimesh.creation.icosphere(subdivisions=4)
    v = np.asarray(ball.vertices)
    bumps = 1.0 + 0.03 * np.sin(25 * v[:, 0]) * np.sin(25 * v[:, 1]) * np.sin(25 * v[:, 2] + 1.0)
    return SurfaceMesh(v * bumps[:, None], ball.faces)


def test_the_carrier_is_smooth_and_embeds_the_object() -> None:
    mesh = bumpy_sphere()
    carrier = carrier_surface(mesh)
    assert np.array_equal(carrier.faces, mesh.faces)

    def tube_solid(m: SurfaceMesh) -> manifold3d.Manifold:
        return manifold3d.Manifold(
            manifold3d.Mesh64(np.array(m.vertices, order="C"), np.array(m.faces, dtype=np.uint64, order="C"))
        )

    outer, inner = tube_solid(carrier), tube_solid(mesh)
    # Embedding: nothing of the object sticks out of the carrier.
    assert (inner - outer).volume() < 1e-9 * inner.volume()

    # Smoother: neighbouring normals agree better than on the bumpy mesh.
    def roughness(m: SurfaceMesh) -> float:
        n = m.face_normals
        return float(np.mean(1.0 - np.einsum("ij,ij->i", n[:, None, :].repeat(3, 1).reshape(-1, 3), n[m.neighbours.ravel()])))

    assert roughness(carrier) < 0.5 * roughness(mesh)


@pytest.mark.parametrize("tilt", [0.0, 0.3, 0.6])
def test_gaps_are_measured_down_each_normal(tilt: float) -> None:
    """Points 0.1 above a unit sphere, their normals tilted: the gap down the tilted normal is the
    chord to the sphere, longer than 0.1 (what the radial normal gives)."""
    ball = trimesh.creation.icosphere(subdivisions=6)
    mesh = SurfaceMesh(ball.vertices, ball.faces)
    angles = np.linspace(0.0, 2 * np.pi, 9)[:-1]
    radial = np.column_stack([np.cos(angles) * 0.6, np.sin(angles) * 0.6, np.full(8, 0.8)])
    sideways = np.cross(radial, [0.0, 0.0, 1.0])
    sideways /= np.linalg.norm(sideways, axis=1, keepdims=True)
    normals = np.cos(tilt) * radial + np.sin(tilt) * sideways
    points = 1.1 * radial
    gaps = gaps_along_normals(mesh, points, normals, np.full(8, -1.0), np.full(8, 1.0))
    # |p - t n| = 1 with |p| = 1.1 and p.n = 1.1 cos(tilt): the nearer root.
    b = 1.1 * np.cos(tilt)
    expected = b - np.sqrt(b * b - (1.1**2 - 1.0))
    assert np.allclose(gaps, expected, rtol=2e-3)  # the icosphere is within 1e-3 of the sphere
    missed = gaps_along_normals(mesh, points, -normals, np.full(8, 0.25), np.full(8, 1.0))
    assert np.array_equal(missed, np.full(8, 0.25))  # pointing away: the guess is kept


def test_a_carrier_crack_follows_the_object_down_into_a_groove() -> None:
    """A straight two-vertex chain 0.01 above a block's top, whose section reaches 0.004 into the
    object, over a V groove 0.01 deep: the straight sweep would pass over the groove; a vertex is
    added over it, hung from the groove's floor."""
    block = manifold3d.Manifold.cube([2.0, 2.0, 1.0], center=True).translate([0.0, 0.0, -0.5])
    groove = manifold3d.Manifold.extrude(manifold3d.CrossSection([[[-0.1, 0.01], [0.0, -0.01], [0.1, 0.01]]]), 4.0)
    groove = groove.rotate([90.0, 0.0, 0.0]).translate([0.0, 2.0, 0.0])
    solid = (block - groove).to_mesh()
    mesh = SurfaceMesh(np.asarray(solid.vert_properties)[:, :3], np.asarray(solid.tri_verts))
    x, z = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    section = np.array([[-0.002, -0.01], [0.002, -0.01], [0.002, 0.014], [-0.002, 0.014]])  # the object: v = 0.01
    chain = Chain(
        np.array([[-0.3, 0.0, 0.01], [0.3, 0.0, 0.01]]),
        np.tile(z, (2, 1)),
        np.tile(x, (2, 1)),
        np.tile(section, (2, 1, 1)),
        start=0,
        end=1,
        levels=np.full(2, 0.01),
    )
    followed = on_object(chain, mesh)
    assert np.allclose(followed.levels[[0, -1]], 0.01)
    deepest = int(np.argmax(followed.levels))
    assert len(followed.points) > 2 and abs(followed.points[deepest, 0]) < 0.02
    assert followed.levels[deepest] > 0.017  # the groove's floor lies 0.02 below the chain
    bottom = followed.sections[deepest, :, 1].max()
    assert bottom - followed.levels[deepest] == pytest.approx(0.004, abs=1e-9)  # as deep into the object as elsewhere
    assert np.allclose(followed.sections[:, :, 1].min(axis=1), -0.01)  # the lid stays
    tube = tube_mesh(followed)
    assert crossing_pairs(tube.vertices, tube.faces).valid
    beside = replace(chain, points=np.array([[0.5, -0.3, 0.01], [0.5, 0.3, 0.01]]), directions=np.tile([0, 1.0, 0], (2, 1)))
    flat = on_object(beside, mesh)  # along the groove, away from it
    assert len(flat.points) == 2 and np.allclose(flat.levels, 0.01)


def test_cracking_on_the_carrier(shipped_templates: dict) -> None:
    mesh = bumpy_sphere()
    template = shipped_templates["stone/branching"]
    anchor = anchor_at(mesh, mesh.vertices[np.argmax(mesh.vertices[:, 2])])
    direct = crack_mesh(mesh, template, anchor, np.array([1.0, 0, 0]), 0.4)
    carried = crack_mesh(mesh, template, anchor, np.array([1.0, 0, 0]), 0.4, carrier=True)
    assert_valid_crack(mesh, carried)
    assert any("folds" in notice and "--carrier" in notice for notice in direct.notices)
    assert not any("folds" in notice for notice in carried.notices)
    assert carried.skeleton.vertex_count > 0
    smooth = icosphere()
    calm = crack_mesh(smooth, template, anchor_at(smooth, [0, 0, 1.0], tolerance=0.01), np.array([1.0, 0, 0]), 0.4)
    assert not any("folds" in notice for notice in calm.notices)


def read_ply_crack(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    data = path.read_bytes()
    header, body = data.split(b"end_header\n", 1)
    lines = header.decode().splitlines()
    n_vertices = int(next(text for text in lines if text.startswith("element vertex")).split()[-1])
    n_faces = int(next(text for text in lines if text.startswith("element face")).split()[-1])
    vertices = np.frombuffer(body[: 24 * n_vertices], dtype="<f8").reshape(-1, 3)
    records = np.frombuffer(body[24 * n_vertices :], dtype=np.dtype([("n", "u1"), ("v", "<i4", (3,)), ("crack", "u1")]))
    assert len(records) == n_faces
    return vertices, records["v"].astype(np.int64), records["crack"].astype(bool)


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".glb"])
def test_cli_carve_writes_the_mesh_and_one_json_line(tmp_path: Path, suffix: str) -> None:
    output = tmp_path / f"cube{suffix}"
    result = run_crackle(
        "carve",
        str(DATA / "cube.off"),
        "--template",
        "stone/branching",
        "--at",
        "0,0,1",
        "--toward",
        "-1,0.2,0",
        "-o",
        str(output),
        "--volume-out",
        str(tmp_path / "v.ply"),
        "--skeleton-out",
        str(tmp_path / "s.obj"),
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert set(summary) == {
        "command",
        "output",
        "triangles_in",
        "triangles_out",
        "volume_in",
        "volume_out",
        "watertight",
        "skeleton_vertices",
        "chains_swept_as_hulls",
        "seconds",
    }
    assert summary["chains_swept_as_hulls"] == 0
    assert set(summary["seconds"]) == {"map", "sweep", "boolean", "weld", "total"}
    assert summary["watertight"] and summary["volume_out"] < summary["volume_in"] and summary["triangles_in"] == 12
    assert output.stat().st_size > 0 and (tmp_path / "v.ply").exists() and (tmp_path / "s.obj").exists()
    if suffix == ".ply":
        vertices, faces, crack = read_ply_crack(output)
        assert len(faces) == summary["triangles_out"] and crack.any() and (~crack).any()
    if suffix == ".obj":
        text = output.read_text()
        assert "g surface" in text and "g crack" in text


@pytest.mark.parametrize(
    "args,message",
    [
        (["MESH_OPEN", "--template", "wood/grain", "--at", "0,0,0", "--toward", "1,0,0"], "not watertight"),
        (["MESH", "--template", "stone/brnching", "--at", "0,0,1", "--toward", "1,0,0"], "did you mean 'branching'"),
        (["MESH", "--template", "stone/branching", "--at", "0,0,3", "--toward", "1,0,0"], "from the surface"),
        (
            ["MESH", "--template", "stone/branching", "--ray", "5,5,5,1,0,0", "--toward", "1,0,0"],
            "misses the object (it points away from the object); the object's nearest point to it is [1.0, 1.0, "
            "1.0], 6.93 from the ray; this ray hits it: --ray=5.0,5.0,5.0,-0.86,-1.0,-1.0",
        ),
        (["MESH", "--template", "stone/branching", "--at", "0,0,1", "--toward", "0,0,1"], "along the surface normal"),
        (
            ["MESH", "--template", "stone/branching", "--at", "0,0,1", "--toward", "1,0,0", "--scale", "-1"],
            "argument --scale: expected a number > 0",
        ),
        (["MESH", "--template", "stone/branching", "--at", "0,0,1", "--toward", "1,0,0", "--format"], "unrecognized arguments"),
        (["MESH", "--template", "stone/branching", "--at", "0,0", "--toward", "1,0,0"], "expected 3 comma-separated"),
        (["MISSING", "--template", "stone/branching", "--at", "0,0,1", "--toward", "1,0,0"], "no such file"),
    ],
)
def test_cli_carve_bad_input_exits_2_without_output(tmp_path: Path, args: list[str], message: str) -> None:
    replace = {
        "MESH": str(DATA / "cube.off"),
        "MESH_OPEN": str(DATA / "elephant-with-holes.off"),
        "MISSING": str(tmp_path / "none.off"),
    }
    output = tmp_path / "out.ply"
    result = run_crackle("carve", *[replace.get(a, a) for a in args], "-o", str(output))
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr
    assert not output.exists()


def test_cli_carve_refuses_an_unknown_output_format(tmp_path: Path) -> None:
    result = run_crackle(
        "carve",
        str(DATA / "cube.off"),
        "--template",
        "stone/branching",
        "--at",
        "0,0,1",
        "--toward",
        "1,0,0",
        "-o",
        str(tmp_path / "out.stl"),
    )
    assert result.returncode == 2 and "cannot write '.stl'" in result.stderr
    assert list(tmp_path.iterdir()) == []


def test_ply_without_provenance() -> None:
    data = ply_bytes(np.zeros((3, 3)), np.array([[0, 1, 2]]))
    assert b"property uchar crack" not in data


@pytest.mark.parametrize("key", ["stone/branching", "clay/network"])
def test_cli_carve_checks_the_volume(tmp_path: Path, key: str) -> None:
    output = tmp_path / "cube.ply"
    result = run_crackle(
        "carve",
        str(DATA / "cube.off"),
        "--template",
        key,
        "--at",
        "0,0,1",
        "--toward",
        "1,0.3,0",
        "-o",
        str(output),
        "--check-volume",
        "--volume-out",
        str(tmp_path / "v.ply"),
    )
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    check = summary["volume_check"]
    cube = load_mesh(DATA / "cube.off").mesh
    # --volume-out is the cutter exactly as subtracted: one closed mesh whose volume is what was removed.
    cutter = trimesh.load(tmp_path / "v.ply", process=False)
    assert cutter.is_watertight and check["parts"] > 1
    # The report is the independent check of that very mesh; exit 1 and a message when it fails.
    assert crossing_pairs(cutter.vertices, cutter.faces).valid == check["valid"]
    assert result.returncode == (0 if check["valid"] and summary["output_weld"]["weld_safe"] else 1), result.stderr
    assert ("not a valid solid" in result.stderr) == (not check["valid"])
    if key == "stone/branching":
        assert check["valid"] and check["crossing_triangle_pairs"] == 0
    assert summary["opened_share"] == 1.0 and "buried" not in result.stderr
    # The output's weld report: the independent count of what a weld at 1e-7 of the size would do.
    carved = trimesh.load(output, process=False)
    assert summary["output_weld"] == weld_report(carved.vertices, carved.faces, 1e-7 * cube.scale).summary()
    assert summary["output_weld"]["weld_safe"], summary["output_weld"]
    removed = summary["volume_in"] - summary["volume_out"]
    common = (solid_of(cube.vertices, cube.faces) ^ solid_of(cutter.vertices, cutter.faces)).volume()
    assert removed == pytest.approx(common, rel=1e-6, abs=weld_slack(cube, cutter.vertices, cutter.faces))


@pytest.mark.parametrize("name", CLOSED_MESHES)
def test_the_fast_off_reader_reads_what_trimesh_reads(name: str) -> None:
    from pipeline.geometry.mesh_files import read_triangle_off

    fast = read_triangle_off(DATA / f"{name}.off")
    reference = trimesh.load(DATA / f"{name}.off", process=False, force="mesh")
    assert fast is not None
    assert np.array_equal(fast[0], reference.vertices) and np.array_equal(fast[1], reference.faces)


@pytest.mark.parametrize(
    "text",
    [
        "OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n",  # a quad
        "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2 255 0 0\n",  # a face colour
        "OFF\n# made by hand\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",  # a comment
        "COFF\n3 1 0\n0 0 0 1 1 1 1\n1 0 0 1 1 1 1\n0 1 0 1 1 1 1\n3 0 1 2\n",
    ],
)
def test_other_off_files_go_to_the_general_reader(tmp_path: Path, text: str) -> None:
    from pipeline.geometry.mesh_files import read_triangle_off

    path = tmp_path / "other.off"
    path.write_text(text)
    assert read_triangle_off(path) is None


def test_a_face_beyond_the_vertices_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "bad.off"
    path.write_text("OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 1 2 3\n3 0 3 7\n")
    with pytest.raises(MeshError, match=r"bad.off: a face refers to vertex 7, but the file has 4 vertices"):
        load_mesh(path)


def test_repairing_a_single_triangle_is_a_clear_error(tmp_path: Path) -> None:
    path = write_off(tmp_path / "bad.off", [[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(MeshError, match="bad.off: the mesh encloses no volume"):
        load_mesh(path, repair=True)


def test_mis_wound_faces_blames_the_fewest() -> None:
    from pipeline.geometry.mesh_files import mis_wound_faces

    box = trimesh.creation.box()
    faces = box.faces.copy()
    assert len(mis_wound_faces(faces)) == 0
    faces[[2, 7]] = faces[[2, 7]][:, ::-1]
    assert mis_wound_faces(faces).tolist() == [2, 7]
    assert mis_wound_faces(box.faces[:, ::-1]).tolist() == []  # all inside out is consistent (turned on load)


@pytest.mark.parametrize("width", [0.02, 0.08])
def test_a_crack_width_makes_the_widest_section_that_wide(width: float) -> None:
    """``width`` (world units) scales every profile across, not down: lookdev widens a crack that
    is thinner than a pixel without a new template."""
    from pipeline.stages.cracking import prepare_crack

    cube = load_mesh(DATA / "cube.off").mesh

    def carved(width: float | None):
        spec = CrackSpec("stone/branching", None, at=(0.0, 0.0, 1.0), ray=None, toward=(1.0, 0.0, 0.0), depth=0.1, width=width)
        crack = prepare_crack(cube, spec, Atlas(ATLAS_ROOT))
        return crack.volume_at(crack.timing.end_time + 1.0)

    def widest(volume) -> float:
        return max(float(np.ptp(chain.sections[..., 0], axis=1).max()) for chain in volume.chains)

    def deepest(volume) -> float:
        return max(float(chain.sections[..., 1].max()) for chain in volume.chains)

    plain, wide = carved(None), carved(width)
    assert widest(wide) == pytest.approx(width, rel=1e-9)
    # Depth is the depth field's: the deepest section moves only by its lid's clearance.
    assert deepest(wide) == pytest.approx(deepest(plain), rel=0.05)
    assert (wide.volume() > plain.volume()) == (widest(wide) > widest(plain))


def test_cli_carve_says_when_the_crack_is_buried(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The notice is the measure's: forced low here (no shipped template is buried any more)."""
    from pipeline.cli import main
    from pipeline.stages.cracking import CrackResult

    monkeypatch.setenv("CRACKLE_ATLAS", str(ATLAS_ROOT))
    monkeypatch.setattr(CrackResult, "opened_share", lambda self, spacing=None: 0.61)
    status = main(
        [
            "carve",
            str(DATA / "cube.off"),
            "--template",
            "stone/branching",
            "--at",
            "0,0,1",
            "--toward",
            "1,0.3,0",
            "-o",
            str(tmp_path / "cube.ply"),
            "--check-volume",
        ]
    )
    captured = capsys.readouterr()
    assert status == 0  # a quality notice, not an invalid result
    assert json.loads(captured.out.strip().splitlines()[-1])["opened_share"] == 0.61
    assert "breaks the surface along 61.0% of its length only" in captured.err


def test_lids_clear_the_surface_over_vertices_under_it() -> None:
    """Chains inside a sphere (r = 0.5), 0.001 to 0.004 under its surface, with radial normals:
    each lid is raised to clear the sphere (the icosphere lies inside it), by no more than the
    depth there or at the middle of a segment next to it, plus the lid's clearance; the part
    below the vertex stays. A chain outside the sphere,
    with its normals up or pointing at the sphere, is returned as it is."""
    ball = trimesh.creation.icosphere(subdivisions=5, radius=0.5)
    mesh = SurfaceMesh(ball.vertices, ball.faces)
    angles = np.linspace(0.2, 0.8, 7)
    radial = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(7)])
    blade = np.array([[-2e-4, -1e-4], [2e-4, -1e-4], [2e-4, 0.005], [-2e-4, 0.005]])  # v down, the lid 1e-4 high

    def chain_at(points: np.ndarray, normals: np.ndarray) -> Chain:
        headings = np.cross(normals, [0.0, 0.0, 1.0])
        return Chain(points, normals, headings, np.tile(blade, (7, 1, 1)), start=0, end=1)

    inside = chain_at((0.5 - np.linspace(0.001, 0.004, 7))[:, None] * radial, radial)
    above = chain_at(0.502 * radial, radial)
    facing = chain_at(0.51 * radial, -radial)
    lifted, same, also_same = sweep_clearance.clear_of_object([inside, above, facing], mesh)
    assert same is above and also_same is facing
    tops = -lifted.sections[..., 1].min(axis=1)
    depths = 0.5 - np.linalg.norm(inside.points, axis=1)
    assert np.all(tops >= depths)
    # No higher than the deepest of the vertex and the middles of its segments, plus its clearance.
    middles = 0.5 - np.linalg.norm(0.5 * (inside.points[1:] + inside.points[:-1]), axis=1)
    nearby = np.maximum(depths, np.maximum(np.append(middles, 0.0), np.insert(middles, 0, 0.0)))
    assert np.all(tops <= nearby + surface_clearance(inside.points, inside.normals, inside.sections) + 1e-9)
    below = inside.sections[..., 1] >= 0
    assert np.array_equal(lifted.sections[..., 1][below], inside.sections[..., 1][below])
    assert np.array_equal(lifted.sections[..., 0], inside.sections[..., 0])


def test_lids_clear_a_ridge_between_two_vertices() -> None:
    """A straight chain whose two vertices lie on a block's top, over a ridge 0.003 high between
    them: its normals agree, so no curvature tells the ridge is there; the segment's probe finds
    it and both lids are raised to clear it."""
    block = manifold3d.Manifold.cube([2.0, 2.0, 1.0], center=True).translate([0.0, 0.0, -0.5])
    ridge = manifold3d.Manifold.extrude(manifold3d.CrossSection([[[-0.01, -0.001], [0.01, -0.001], [0.0, 0.003]]]), 4.0)
    solid = (block + ridge.rotate([90.0, 0.0, 0.0]).translate([0.0, 2.0, 0.0])).to_mesh()
    mesh = SurfaceMesh(np.asarray(solid.vert_properties)[:, :3], np.asarray(solid.tri_verts))
    blade = np.array([[-2e-4, -1e-4], [2e-4, -1e-4], [2e-4, 0.005], [-2e-4, 0.005]])
    chain = Chain(
        np.array([[-0.05, 0.0, 0.0], [0.05, 0.0, 0.0]]),
        np.tile([0.0, 0, 1], (2, 1)),
        np.tile([1.0, 0, 0], (2, 1)),
        np.tile(blade, (2, 1, 1)),
        start=0,
        end=1,
    )
    (lifted,) = sweep_clearance.clear_of_object([chain], mesh)
    assert np.allclose(-lifted.sections[..., 1].min(axis=1), 0.003)
    assert np.array_equal(
        lifted.sections[..., 1][chain.sections[..., 1] >= 0], chain.sections[..., 1][chain.sections[..., 1] >= 0]
    )
