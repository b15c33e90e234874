"""Pieces and breaking (issue 38): a carved object's connected components with stable ids, the
scene's ``pieces`` table, dust, and pieces that fall as rigid bodies (MuJoCo)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import ATLAS_ROOT
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.cli import main
from pipeline.crack.atlas import Atlas
from pipeline.geometry import pieces as P
from pipeline.geometry.rigid_bodies import Body, simulate
from pipeline.geometry.solid_check import winding_numbers
from pipeline.geometry.surface import closed_and_oriented

REPO = Path(__file__).resolve().parents[1]


def boxes(specs) -> tuple[np.ndarray, np.ndarray]:
    """Disjoint boxes ``(centre, extents)`` as one mesh."""
    vertices, faces = [], []
    for centre, extents in specs:
        box = trimesh.creation.box(extents=extents)
        box.apply_translation(centre)
        faces.append(box.faces + sum(len(v) for v in vertices))
        vertices.append(box.vertices)
    return np.vstack(vertices), np.vstack(faces)


# --- pieces of a mesh ---------------------------------------------------------------------------------


def test_pieces_are_components_numbered_by_volume() -> None:
    vertices, faces = boxes([((0, 0, 0), (1, 1, 1)), ((3, 0, 0), (2, 1, 1)), ((0, 4, 0), (0.5, 0.5, 0.5))])
    crack = np.zeros(len(faces), bool)
    crack[:4] = True
    pieces = P.pieces_of(vertices, faces, crack)
    assert [piece.id for piece in pieces] == [0, 1, 2]
    assert [piece.volume for piece in pieces] == pytest.approx([2.0, 1.0, 0.125])
    np.testing.assert_allclose(pieces[0].centroid, [3, 0, 0], atol=1e-12)
    np.testing.assert_allclose(pieces[1].bounds, [[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]])
    assert pieces[1].interior_faces == 4 and all(piece.closed for piece in pieces)


def test_ids_do_not_depend_on_the_order_of_faces() -> None:
    vertices, faces = boxes([((0, 0, 0), (1, 1, 1)), ((3, 0, 0), (2, 1, 1)), ((0, 4, 0), (0.5, 0.5, 0.5))])
    order = np.random.default_rng(3).permutation(len(faces))
    first = {piece.id: piece.volume for piece in P.pieces_of(vertices, faces, np.zeros(len(faces), bool))}
    second = {piece.id: piece.volume for piece in P.pieces_of(vertices, faces[order], np.zeros(len(faces), bool))}
    assert first == second


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(0.1, 2.0), st.floats(0.1, 2.0), st.floats(0.1, 2.0)), min_size=1, max_size=6))
def test_piece_volumes_add_up_and_each_piece_is_closed(extents) -> None:
    specs = [((4.0 * k, 0.0, 0.0), size) for k, size in enumerate(extents)]
    vertices, faces = boxes(specs)
    pieces = P.pieces_of(vertices, faces, np.zeros(len(faces), bool))
    assert len(pieces) == len(extents)
    assert sum(piece.volume for piece in pieces) == pytest.approx(sum(a * b * c for a, b, c in extents))
    assert all(piece.closed for piece in pieces)
    volumes = [piece.volume for piece in pieces]
    assert all(a >= b - 1e-12 for a, b in zip(volumes, volumes[1:]))  # largest first (ties by centroid)


def test_an_open_or_misoriented_piece_is_not_closed() -> None:
    vertices, faces = boxes([((0, 0, 0), (1, 1, 1))])
    assert closed_and_oriented(faces, len(vertices))
    assert not closed_and_oriented(faces[1:], len(vertices))
    flipped = faces.copy()
    flipped[0] = flipped[0, ::-1]
    assert not closed_and_oriented(flipped, len(vertices))


def test_a_piece_at_an_earlier_time_is_named_by_the_largest_final_piece_it_holds() -> None:
    # Final: three boxes. Earlier: the first two joined by a bridge (one piece), the third apart.
    final_vertices, final_faces = boxes([((0, 0, 0), (1, 1, 1)), ((2, 0, 0), (2, 1, 1)), ((0, 4, 0), (0.5, 0.5, 0.5))])
    final = P.pieces_of(final_vertices, final_faces, np.zeros(len(final_faces), bool))
    markers = P.final_markers(final_vertices, final_faces, final)
    joined = trimesh.creation.box(extents=(3.5, 1, 1))
    joined.apply_translation((1.25, 0, 0))
    small = trimesh.creation.box(extents=(0.5, 0.5, 0.5))
    small.apply_translation((0, 4, 0))
    vertices = np.vstack([small.vertices, joined.vertices])
    faces = np.vstack([small.faces, joined.faces + len(small.vertices)])
    earlier = P.pieces_of(vertices, faces, np.zeros(len(faces), bool), markers)
    assert sorted(piece.id for piece in earlier) == [0, 2]  # the joined piece holds final 0 (the larger) and 1
    assert next(piece for piece in earlier if piece.id == 2).volume == pytest.approx(0.125)


@pytest.mark.parametrize("policy", ["merge", "drop"])
def test_dust_is_merged_into_the_nearest_piece_or_dropped(policy: str) -> None:
    vertices, faces = boxes([((0, 0, 0), (1, 1, 1)), ((5, 0, 0), (1, 1, 1)), ((5.8, 0, 0), (0.01, 0.01, 0.01))])
    pieces = P.pieces_of(vertices, faces, np.zeros(len(faces), bool))
    settled, dropped = P.settle_dust(pieces, sum(piece.volume for piece in pieces), 1e-3, policy)
    assert len(settled) == 2
    dust = next(piece for piece in pieces if piece.volume < 1e-5)
    if policy == "drop":
        assert sorted(dropped.tolist()) == sorted(dust.faces.tolist())
    else:
        assert len(dropped) == 0
        host = next(piece for piece in settled if set(dust.faces.tolist()) <= set(piece.faces.tolist()))
        np.testing.assert_allclose(host.centroid[0], 5.0, atol=1e-3)  # the nearer box took it
        assert sum(piece.volume for piece in settled) == pytest.approx(sum(piece.volume for piece in pieces))


def test_an_unknown_dust_policy_is_refused() -> None:
    vertices, faces = boxes([((0, 0, 0), (1, 1, 1))])
    with pytest.raises(ValueError, match="small-piece policy"):
        P.settle_dust(P.pieces_of(vertices, faces, np.zeros(len(faces), bool)), 1.0, 1e-3, "keep")


def test_winding_numbers_tell_inside_from_outside() -> None:
    vertices, faces = boxes([((0, 0, 0), (1, 1, 1))])
    numbers = winding_numbers(vertices, faces, np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.49, 0.49, 0.49]]))
    np.testing.assert_allclose(numbers, [1.0, 0.0, 1.0], atol=1e-9)


# --- pieces of a scene's object --------------------------------------------------------------------------

PANE_SCENE = """
version = 1
name = "pane"
seed = 2
[render]
resolution = [32, 24]
spp = 1
frames = [0, {last}]
fps = 24
[camera]
fov = 40.0
keys = [{{ time = 0.0, origin = [0.0, -1.0, 0.8], target = [0.0, 0.0, 0.1] }}]
[environment]
radiance = [0.6, 0.6, 0.6]
[[objects]]
name = "table"
primitive = "box"
size = [1.2, 1.0, 0.06]
translate = [0.0, 0.0, -0.03]
material = {{ type = "wood" }}
[[objects]]
name = "pane"
primitive = "pane"
size = [0.4, 0.3, 0.004]
translate = [0.0, 0.0, 0.1]
material = "glass"
{extra}
[[objects.cracks]]
template = "glass/star"
ray = [0.01, 0.01, 1.0, 0.0, 0.0, -1.0]
toward = [1.0, 0.0, 0.0]
scale = 0.12
depth = 0.01
duration = 0.3
"""


def pane_scene(tmp_path: Path, extra: str = "", last: int = 12) -> Path:
    path = tmp_path / "pane.toml"
    path.write_text(PANE_SCENE.format(extra=extra, last=last))
    return path


def graph_of(path: Path, cache_root: Path | None = None):
    from pipeline.stages.cache import StageCache
    from pipeline.stages.graph import SceneGraph, checked_scene

    atlas = Atlas(ATLAS_ROOT)
    cache = StageCache(cache_root)
    return SceneGraph(checked_scene(path, atlas, cache), atlas, cache)


def world_volume(frame) -> float:
    from pipeline.geometry.surface import signed_volume

    vertices = np.concatenate([frame.surface.vertices, frame.crack.vertices])
    faces = np.concatenate([frame.surface.faces, frame.crack.faces + len(frame.surface.vertices)])
    return signed_volume(vertices, faces)


@pytest.fixture(scope="module")
def pane_frames(tmp_path_factory: pytest.TempPathFactory):
    path = pane_scene(tmp_path_factory.mktemp("pane"), "pieces = { min_share = 0.001 }")
    graph = graph_of(path)
    return graph, [graph.object_at(1, frame) for frame in (2, 5, 8, 12)]


def test_a_through_crack_splits_the_pane_and_the_pieces_add_up(pane_frames) -> None:
    graph, frames = pane_frames
    last = frames[-1]
    assert len(last.pieces) > 5
    assert sum(piece.volume for piece in last.pieces) == pytest.approx(world_volume(last), rel=1e-9)
    assert all(piece.closed for piece in last.pieces)
    labels = np.concatenate([last.surface_pieces, last.crack_pieces])
    assert set(labels.tolist()) == {piece.id for piece in last.pieces}


def test_ids_are_stable_as_the_crack_grows(pane_frames) -> None:
    """Pieces only split: each id of a later frame that was there before keeps its place, and a
    split's part that holds the largest final piece keeps the id."""
    _, frames = pane_frames
    counts = [len(frame.pieces) for frame in frames]
    assert counts == sorted(counts) and counts[0] < counts[-1]
    for before, after in zip(frames, frames[1:]):
        earlier = {piece.id: piece for piece in before.pieces}
        for piece in after.pieces:
            if piece.id in earlier:
                # The same piece, or a part of it: its centroid lies within the earlier bounds.
                low, high = earlier[piece.id].bounds
                assert np.all(piece.centroid >= low - 1e-9) and np.all(piece.centroid <= high + 1e-9)


def test_ids_are_the_same_on_every_run(pane_frames, tmp_path: Path) -> None:
    graph, frames = pane_frames
    again = graph_of(graph.scene.path).object_at(1, 12)
    assert [(piece.id, piece.volume) for piece in again.pieces] == [(piece.id, piece.volume) for piece in frames[-1].pieces]


def test_a_crack_that_does_not_cut_through_leaves_one_piece(tmp_path: Path) -> None:
    path = pane_scene(tmp_path, "pieces = { min_share = 0.001 }").read_text().replace("depth = 0.01", "depth = 0.001")
    (tmp_path / "shallow.toml").write_text(path)
    frame = graph_of(tmp_path / "shallow.toml").object_at(1, 12)
    assert [piece.id for piece in frame.pieces] == [0]


@pytest.mark.parametrize(
    "selector", ["{ remove = [1, 2] }", "{ remove = { smallest = 2 } }", "{ keep = { largest = 1 } }", "containing", "within"]
)
def test_the_pieces_table_removes_what_its_selector_names(pane_frames, tmp_path: Path, selector: str) -> None:
    graph, frames = pane_frames
    full = frames[-1]
    shard = next(piece for piece in full.pieces if piece.id == 1)
    to_world = graph.scene.objects[1].to_world()
    if selector == "containing":
        # A point inside shard 1 (just under its largest face), world space.
        item = graph.prepared(1)
        from pipeline.stages.frames import carved_at

        carved = carved_at(item, 12 / 24)
        point = P.final_markers(carved.vertices, carved.faces, (shard,))[0][0]
        world = point @ to_world[:3, :3].T + to_world[:3, 3]
        selector = f"{{ remove = {{ containing = {[float(v) for v in world]} }} }}"
    elif selector == "within":
        world = shard.centroid @ to_world[:3, :3].T + to_world[:3, 3]
        selector = f"{{ remove = {{ within = {{ center = {[float(v) for v in world]}, radius = 1e-4 }} }} }}"
    frame = graph_of(pane_scene(tmp_path, f"pieces = {selector}")).object_at(1, 12)
    kept = {piece.id for piece in frame.pieces}
    everything = {piece.id: piece for piece in full.pieces}
    removed = set(everything) - kept
    assert removed and kept
    if "[1, 2]" in selector:
        assert removed == {1, 2}
    if "smallest" in selector:
        assert removed == {piece.id for piece in sorted(full.pieces, key=lambda p: (p.volume, p.id))[:2]}
    if "largest" in selector:
        assert kept == {0}
    if "containing" in selector or "within" in selector:
        assert removed == {1}
    assert world_volume(frame) == pytest.approx(sum(everything[i].volume for i in kept), rel=1e-9)


@pytest.mark.parametrize(
    ("field", "message"),
    [
        ("pieces = 3", "must be a table"),
        ("pieces = { remove = [1], keep = [2] }", "give remove or keep, not both"),
        ("pieces = { remove = [-1] }", "must be a list of piece ids"),
        ("pieces = { remove = { near = 1 } }", "unknown field"),
        ("pieces = { remove = { containing = 3 } }", "must be a point [x, y, z] or a list of them"),
        ("pieces = { remove = { within = { center = [0, 0, 0] } } }", "needs center = [x, y, z] and radius"),
        ("pieces = { remove = { within = 2 } }", "must be a table"),
        ('pieces = { small = "keep" }', "unknown policy"),
        ("pieces = { min_share = 2 }", "must be a finite number"),
        ('break = { pieces = "all" }', "needs time"),
        ("break = 1", "must be a table"),
        ("break = { time = 0.1, impulse = { strength = 1 } }", "needs point = [x, y, z]"),
        ("break = { time = 0.1, impulse = 2 }", "must be a table"),
        ("break = { time = 0.1, substeps = 0 }", "must be a whole number"),
        ('break = { time = 0.1, pieces = "some" }', "must be a table"),
    ],
)
def test_bad_pieces_and_break_fields_are_named(tmp_path: Path, field: str, message: str) -> None:
    from pipeline.scene.loader import load_scene
    from pipeline.scene.model import SceneError

    path = pane_scene(tmp_path, field)
    with pytest.raises(SceneError) as caught:
        load_scene(path, Atlas(ATLAS_ROOT))
    assert message in str(caught.value)
    assert "pane.toml:" in str(caught.value)


def test_pieces_on_an_uncracked_object_are_an_error(tmp_path: Path) -> None:
    from pipeline.scene.loader import load_scene
    from pipeline.scene.model import SceneError

    text = (
        pane_scene(tmp_path)
        .read_text()
        .replace('material = { type = "wood" }', 'material = { type = "wood" }\npieces = { remove = [1] }')
    )
    (tmp_path / "bad.toml").write_text(text)
    with pytest.raises(SceneError, match="no crack to split it"):
        load_scene(tmp_path / "bad.toml", Atlas(ATLAS_ROOT))


def test_carve_writes_each_piece_and_their_table(tmp_path: Path, capsys) -> None:
    path = pane_scene(tmp_path)
    out = tmp_path / "pieces"
    assert (
        main(
            [
                "carve",
                str(path),
                "--object",
                "pane",
                "--frame",
                "12",
                "-o",
                str(tmp_path / "pane.ply"),
                "--pieces",
                str(out),
                "--no-cache",
            ]
        )
        == 0
    )
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    table = json.loads((out / "pane.pieces.json").read_text())
    assert report["pieces"]["count"] == len(table["pieces"]) > 5
    whole = trimesh.load(tmp_path / "pane.ply", process=False)
    # Welded on load: the rendered mesh splits vertices where the surface meets the crack walls.
    parts = [trimesh.load(out / f"pane.piece_{piece['id']}.ply", process=True) for piece in table["pieces"]]
    assert sum(len(part.faces) for part in parts) == len(whole.faces)
    assert all(part.is_watertight for part in parts)


def test_carve_of_a_mesh_writes_its_pieces(tmp_path: Path, capsys) -> None:
    vertices, faces = boxes([((0, 0, 0), (1, 1, 0.02))])
    trimesh.Trimesh(vertices, faces, process=False).export(tmp_path / "slab.ply")
    arguments = ["carve", str(tmp_path / "slab.ply"), "--template", "glass/star", "--ray=0.01,0.01,1,0,0,-1"]
    arguments += [
        "--toward",
        "1,0,0",
        "--scale",
        "0.3",
        "--depth",
        "0.05",
        "-o",
        str(tmp_path / "out.ply"),
        "--pieces",
        str(tmp_path / "p"),
    ]
    assert main([*arguments, "--atlas", str(ATLAS_ROOT)]) == 0
    table = json.loads((tmp_path / "p" / "pieces.json").read_text())
    assert len(table["pieces"]) > 1 and (tmp_path / "p" / "piece_0.ply").is_file()


# --- breaking ------------------------------------------------------------------------------------------------

BREAK = "break = { time = 0.5, impulse = { point = [0.01, 0.01, 0.3], strength = 0.3 } }"


@pytest.fixture(scope="module")
def broken(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("broken")
    path = pane_scene(folder, BREAK, last=36)
    graph = graph_of(path, folder / "cache")
    return graph, graph.simulation(1)


def test_pieces_fall_onto_the_table_and_come_to_rest(broken) -> None:
    graph, motion = broken
    simulation = motion.simulation
    assert len(motion.moving) > 3 and 0 not in motion.moving  # the largest stays put
    heights = simulation.positions[:, :, 2]
    assert heights[0].min() > 0.09 and heights[-1].max() < 0.03  # from the pane's height onto the table
    assert heights[-1].min() > 0.0  # nothing fell through it
    speeds = np.linalg.norm(np.diff(simulation.positions[-4:], axis=0), axis=2) * graph.scene.render.fps
    assert speeds.max() < 1e-3  # at rest, and staying there


def test_energy_never_grows_and_penetration_stays_small(broken) -> None:
    _, motion = broken
    energy = motion.simulation.energy
    # The integrator's own error (semi-implicit steps) may add a trace; contacts and the blow add nothing.
    assert np.diff(energy).max() <= 5e-3 * energy[0]
    assert energy[-1] < 0.1 * energy[0]
    assert motion.simulation.penetration.max() < 0.002  # metres: under half the pane's 4 mm


def test_the_simulation_is_the_same_on_every_run(broken) -> None:
    graph, motion = broken
    again = graph._simulate(1)
    assert np.array_equal(again.simulation.positions, motion.simulation.positions)
    assert np.array_equal(again.simulation.rotations, motion.simulation.rotations)


def test_frames_after_the_break_move_the_pieces_rigidly(broken) -> None:
    graph, motion = broken
    rest = graph.rest_frame(1)
    frame = graph.object_at(1, 30)
    for piece in motion.moving[:3]:
        transform = motion.transforms(30)[piece]
        chosen = rest.surface_pieces == piece
        used = np.unique(rest.surface.faces[chosen])
        moved = frame.surface.vertices[used]
        expected = rest.surface.vertices[used] @ transform[:3, :3].T + transform[:3, 3]
        np.testing.assert_allclose(moved, expected, atol=1e-12)
        if rest.surface.normals is not None:
            np.testing.assert_allclose(frame.surface.normals[used], rest.surface.normals[used] @ transform[:3, :3].T, atol=1e-12)
    still = rest.surface_pieces == 0
    used = np.unique(rest.surface.faces[still])
    np.testing.assert_array_equal(frame.surface.vertices[used], rest.surface.vertices[used])


def test_before_the_break_the_crack_grows_as_without_one(broken, tmp_path: Path) -> None:
    graph, _ = broken
    plain = graph_of(pane_scene(tmp_path, "pieces = { min_share = 0.001 }", last=36))
    for frame in (3, 10):
        with_break, without = graph.object_at(1, frame), plain.object_at(1, frame)
        np.testing.assert_array_equal(with_break.surface.vertices, without.surface.vertices)
        np.testing.assert_array_equal(with_break.crack.faces, without.crack.faces)


def test_the_simulation_is_a_cached_stage(broken) -> None:
    graph, motion = broken
    fresh = graph_of(graph.scene.path, graph.cache.root)
    assert np.array_equal(fresh.simulation(1).simulation.positions, motion.simulation.positions)
    assert fresh.cache.stats.hits.get("simulation", 0) == 1 and not fresh.cache.stats.misses.get("simulation")


def test_a_body_on_the_floor_stays_there() -> None:
    """The engine's floor: a resting cube neither sinks nor drifts (MuJoCo's own contact)."""
    vertices, _ = boxes([((0, 0, 0.05), (0.1, 0.1, 0.1))])
    floor, _ = boxes([((0, 0, -0.05), (2, 2, 0.1))])
    result = simulate([Body(vertices, np.array([0, 0, 0.05]), np.zeros(3))], [floor], (0, 0, -9.81), [0.0, 0.5, 1.0], 1 / 576)
    np.testing.assert_allclose(result.positions[:, 0], [[0, 0, 0.05]] * 3, atol=2e-4)


def test_export_writes_one_prim_per_piece_with_its_motion(broken, tmp_path: Path) -> None:
    """The stage holds each piece as ``<object>/piece_<id>``: visible once it has split off, its
    geometry held from the break and moved by its time-sampled transform; at every frame the
    visible pieces, moved, are the triangles the renderer receives."""
    from pxr import Usd, UsdGeom

    from pipeline.export.usd import validation_errors

    graph, motion = broken
    out = tmp_path / "broken.usdc"
    assert main(["export", str(graph.scene.path), "-o", str(out), "--cache", str(graph.cache.root), "-q"]) == 0
    assert validation_errors(out) == []
    stage = Usd.Stage.Open(str(out))
    pane = stage.GetPrimAtPath("/World/Objects/pane")
    assert pane.GetTypeName() == "Xform"
    prims = {child.GetName(): UsdGeom.Mesh(child) for child in pane.GetChildren()}
    assert "piece_0" in prims and all(name.startswith("piece_") for name in prims)
    for frame in (2, 8, 20, 36):
        rendered = graph.object_at(1, frame)
        expected = np.sort(
            np.concatenate(
                [mesh.vertices[mesh.faces].reshape(-1, 9) for mesh in (rendered.surface, rendered.crack) if len(mesh.faces)]
            ),
            axis=0,
        )
        triangles, visible = [], []
        for name, mesh in prims.items():
            if UsdGeom.Imageable(mesh).ComputeVisibility(frame) == UsdGeom.Tokens.invisible:
                assert len(mesh.GetFaceVertexCountsAttr().Get(frame)) == 0  # no faces either (Blender reads no visibility)
                continue
            visible.append(int(name.split("_")[1]))
            to_world = np.array(mesh.ComputeLocalToWorldTransform(frame)).T
            points = np.array(mesh.GetPointsAttr().Get(frame), dtype=np.float64)
            points = points @ to_world[:3, :3].T + to_world[:3, 3]
            faces = np.array(mesh.GetFaceVertexIndicesAttr().Get(frame)).reshape(-1, 3)
            triangles.append(points[faces].reshape(-1, 9))
        assert sorted(visible) == sorted(piece.id for piece in rendered.pieces)
        np.testing.assert_allclose(np.sort(np.concatenate(triangles), axis=0), expected, atol=2e-6)
    moving = prims[f"piece_{motion.moving[0]}"]
    assert len(UsdGeom.Xformable(moving).GetOrderedXformOps()[0].GetAttr().GetTimeSamples()) > 5  # it falls


def test_an_egg_with_a_wall_is_a_shell() -> None:
    from pipeline.geometry.primitives import primitive_mesh
    from pipeline.geometry.surface import signed_volume

    solid = primitive_mesh("egg", (0.35, 1.0))
    shell = primitive_mesh("egg", (0.35, 1.0, 0.02))
    inner = primitive_mesh("egg", (0.33, 0.96))
    assert signed_volume(shell.vertices, shell.faces) == pytest.approx(
        signed_volume(solid.vertices, solid.faces) - signed_volume(inner.vertices, inner.faces), rel=1e-9
    )
    assert closed_and_oriented(shell.faces, len(shell.vertices))


@pytest.mark.parametrize(
    ("size", "message"), [((0.35, 1.0, 0.2), "must be thinner than a quarter"), ((0.35, 1.0, -0.01), "must be > 0")]
)
def test_a_bad_eggshell_wall_is_refused(size, message: str) -> None:
    from pipeline.geometry.mesh_files import MeshError
    from pipeline.geometry.primitives import primitive_mesh

    with pytest.raises(MeshError, match=message):
        primitive_mesh("egg", size)
