"""Carving volumes (paper, Sections 3.2-3.4): chains, tubes, end volumes, adaptive resampling."""

from __future__ import annotations

from dataclasses import replace

import manifold3d
import numpy as np
import pytest
from conftest import V_PROFILE
from helpers.meshes import grid, sphere
from helpers.templates import sharp_turn, uniform_template
from hypothesis import given, settings
from hypothesis import strategies as st

import pipeline.geometry.cutter.folding as cutter_folding
import pipeline.geometry.sweep.tubes as tubes
from pipeline.crack.pattern import Arc, CrackPattern
from pipeline.crack.profile import ProfileCurve
from pipeline.crack.template import CrackTemplate, NodeProfiles
from pipeline.geometry.cutter.folding import TURN_CHECK, folding_chains, hull_tube
from pipeline.geometry.cutter.junctions import End, trim_distance
from pipeline.geometry.cutter.solid import CarvingVolume, unclosed_parts
from pipeline.geometry.cutter.volume import carving_volume, joined_volume
from pipeline.geometry.skeleton import anchor_at, map_pattern
from pipeline.geometry.solid_check import crossing_pairs, winding_numbers
from pipeline.geometry.surface import signed_volume
from pipeline.geometry.sweep.building import SHARP_TURN, build_chains
from pipeline.geometry.sweep.cache import SweepCache
from pipeline.geometry.sweep.chain import Chain, releveled
from pipeline.geometry.sweep.cuts import ROLL_CUT, ends_on_own_side, segment_rolls, split_at_rolls
from pipeline.geometry.sweep.folds import folded_segments
from pipeline.geometry.sweep.resampling import resample_chain
from pipeline.geometry.sweep.sections import axis_leans, fold_lean, raised
from pipeline.geometry.sweep.swept import DEGENERATE_SHARE, contracted, split_where_it_returns
from pipeline.geometry.sweep.tubes import chain_tube, convex_pieces, tube_mesh


def tube_solid(vertices: np.ndarray, faces: np.ndarray) -> manifold3d.Manifold:
    return manifold3d.Manifold(manifold3d.Mesh64(np.array(vertices, order="C"), np.array(faces, dtype=np.uint64, order="C")))


SHAPED = {"tips": {"length": 0.35, "width": 0.08}, "variation": {"length": 0.2}, "widen": {"junctions": 0.2, "root": 0.5}}


def shaped_template(key: str, shipped_templates: dict):
    """``key`` synthesized again from its recipe with tapered tips, varied and widened sections (issue 36)."""
    from pipeline.crack.synthesis import synthesize

    template = shipped_templates[key]
    return synthesize({**template.synthesis, **SHAPED, "name": template.name, "material": template.material})


@pytest.mark.parametrize(
    "key, shaped",
    [
        ("glass/star", False),
        ("ice/impact", False),
        ("stone/eggshell", False),
        ("wood/grain", False),
        ("clay/network", False),
        ("metal/branching", False),
        ("glass/star", True),
        ("ice/impact", True),
        ("stone/eggshell", True),
    ],
)
def test_the_carving_volume_is_one_valid_closed_solid(key: str, shaped: bool, shipped_templates: dict) -> None:
    """Bodies and junction solids glued at shared rings: a closed, outward mesh whose parts are
    each closed there, that no triangle crosses (checked without manifold3d), and whose volume
    manifold3d agrees with; with sections shaped along the pattern too."""
    template = shaped_template(key, shipped_templates) if shaped else shipped_templates[key]
    mesh = sphere(3)
    skeleton = map_pattern(mesh, template.pattern, anchor_at(mesh, [0, 0, 1.0], tolerance=0.02), np.array([1.0, 0, 0]), 0.4)
    volume = carving_volume(skeleton, template, 0.4)
    assert volume.folds == 0 and volume.fallbacks == 0
    cutter = tube_solid(volume.vertices, volume.faces)
    assert cutter.status() == manifold3d.Error.NoError
    assert cutter.volume() == pytest.approx(volume.volume(), rel=1e-9) and volume.volume() > 0
    assert crossing_pairs(volume.vertices, volume.faces, volume.parts).valid
    assert unclosed_parts(volume.faces, len(volume.vertices), volume.parts) == []
    if any(template.pattern.degrees >= 3):
        assert volume.junctions > 0


def test_chains_break_at_n_ary_nodes_and_sharp_turns(y_pattern: CrackPattern, square_pattern: CrackPattern) -> None:
    mesh = grid()
    anchor = anchor_at(mesh, [0.0, 0.0, 0.0])
    # A Y: three chains meet at its n-ary node (joined there by a junction solid).
    chains = build_chains(
        map_pattern(mesh, y_pattern, anchor, np.array([1.0, 0, 0]), 1.0), uniform_template(y_pattern, V_PROFILE), 1.0
    )
    assert len(chains) == 3
    assert sum(1 in (c.start, c.end) for c in chains) == 3
    # Gentle turns at binary nodes: one chain.
    straight = CrackPattern(4, (Arc(0, 1, 0.5, 0.0), Arc(1, 2, 0.5, 0.2), Arc(2, 3, 0.5, -0.2)))
    chains = build_chains(
        map_pattern(mesh, straight, anchor, np.array([1.0, 0, 0]), 1.0), uniform_template(straight, V_PROFILE), 1.0
    )
    assert len(chains) == 1 and not chains[0].loop
    # A right-angle turn at a binary node: two chains, joined like an n-ary node.
    corner = CrackPattern(3, (Arc(0, 1, 0.5, 0.0), Arc(1, 2, 0.5, np.pi / 2)))
    chains = build_chains(map_pattern(mesh, corner, anchor, np.array([1.0, 0, 0]), 1.0), uniform_template(corner, V_PROFILE), 1.0)
    assert len(chains) == 2
    # A cycle with only binary nodes: its chains and their junctions close on themselves.
    skeleton = map_pattern(mesh, square_pattern, anchor, np.array([1.0, 0, 0]), 0.5)
    volume = carving_volume(skeleton, uniform_template(square_pattern, V_PROFILE), 0.5)
    assert tube_solid(volume.vertices, volume.faces).status() == manifold3d.Error.NoError
    assert crossing_pairs(volume.vertices, volume.faces, volume.parts).valid
    # A loop chain (no ends) is a closed torus-like tube on its own.
    turn = 2 * np.pi / 8  # an octagon: 45-degree turns, below the sharp-turn limit
    loop = CrackPattern.measured(8, tuple(Arc(k, (k + 1) % 8, 0.25, turn if k else 0.0, closing=(k == 7)) for k in range(8)))
    chains = build_chains(map_pattern(mesh, loop, anchor, np.array([1.0, 0, 0]), 1.0), uniform_template(loop, V_PROFILE), 1.0)
    assert len(chains) == 1 and chains[0].loop
    for chain in chains:
        vertices, faces = chain_tube(chain)
        assert tube_solid(vertices, faces).status() == manifold3d.Error.NoError


def test_open_profiles_get_a_lid_above_the_surface(y_pattern: CrackPattern) -> None:
    mesh = grid()
    template = uniform_template(y_pattern, V_PROFILE)
    chains = build_chains(map_pattern(mesh, y_pattern, anchor_at(mesh, [0, 0, 0]), np.array([1.0, 0, 0]), 1.0), template, 1.0)
    rings = chains[0].rings()
    assert rings[..., 2].max() > 0.0  # the lid pokes out of the surface
    assert rings[..., 2].min() == pytest.approx(-V_PROFILE.depth, rel=0.05)


def test_a_crack_that_shrinks_to_a_point_ends_in_an_apex() -> None:
    pattern = CrackPattern(2, (Arc(0, 1, 1.0, 0.0),))
    point = ProfileCurve.point()
    template = CrackTemplate(
        "t", "stone", pattern, (NodeProfiles.uniform(pattern.ways(0), V_PROFILE), NodeProfiles.uniform(pattern.ways(1), point))
    )
    mesh = grid()
    volume = carving_volume(map_pattern(mesh, pattern, anchor_at(mesh, [0, 0, 0]), np.array([1.0, 0, 0]), 1.0), template, 1.0)
    tube = tube_solid(*volume.tubes[0])
    assert tube.status() == manifold3d.Error.NoError and tube.volume() > 0


def test_resampling_removes_the_self_intersection_of_a_sharp_turn() -> None:
    skeleton, template = sharp_turn()
    raw = build_chains(skeleton, template, 1.0)
    assert sum(folded_segments(chain) for chain in raw) > 0
    unresampled = carving_volume(skeleton, template, 1.0, resample=False)
    assert unresampled.folds > 0
    resampled = carving_volume(skeleton, template, 1.0, resample=True)
    assert resampled.folds == 0
    for chain in resampled.chains:
        gaps = np.linalg.norm(np.diff(chain.points, axis=0), axis=1)
        reach = chain.radii[:-1] + chain.radii[1:]
        assert np.all(gaps[1:-1] >= reach[1:-1] - 1e-12)  # merged where sections could meet
        assert np.all(gaps <= 2 * reach + 1e-12)  # split where too long
    for vertices, faces in resampled.tubes:
        assert tube_solid(vertices, faces).status() == manifold3d.Error.NoError


def test_resampling_splits_long_segments_and_keeps_the_ends() -> None:
    pattern = CrackPattern(2, (Arc(0, 1, 2.0, 0.0),))
    template = uniform_template(pattern, V_PROFILE)
    mesh = grid(n=2)
    chain = build_chains(map_pattern(mesh, pattern, anchor_at(mesh, [-1.0, 0.1, 0]), np.array([1.0, 0, 0]), 1.0), template, 1.0)[
        0
    ]
    resampled = resample_chain(chain)
    assert len(resampled.points) > len(chain.points)
    np.testing.assert_allclose(resampled.points[0], chain.points[0])
    np.testing.assert_allclose(resampled.points[-1], chain.points[-1])


def test_the_sweep_cache_reuses_unchanged_chains_and_forgets_old_ones(shipped_templates: dict) -> None:
    from pipeline.geometry.sweep.cache import SweepCache

    template = shipped_templates["stone/branching"]
    mesh = sphere(3)
    skeleton = map_pattern(mesh, template.pattern, anchor_at(mesh, [0, 0, 1.0], tolerance=0.02), np.array([1.0, 0, 0]), 0.4)
    cache = SweepCache()
    first = carving_volume(skeleton, template, 0.4, cache=cache)
    cache.next_frame()
    again = carving_volume(skeleton, template, 0.4, cache=cache)
    assert all(a[0] is b[0] for a, b in zip(first.tubes, again.tubes))  # reused, not recomputed
    plain = carving_volume(skeleton, template, 0.4)
    assert all(np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) for a, b in zip(first.tubes, plain.tubes))
    cache.next_frame()
    cache.next_frame()
    assert len(cache) == 0


def straight_chain(
    start: int,
    end: int,
    heading: np.ndarray,
    length: float,
    normal: np.ndarray,
    width: float = 2e-3,
    depth: float = 0.3,
    rings: int = 11,
    origin: np.ndarray | None = None,
) -> Chain:
    """A straight chain of a thin blade (``width`` x ``depth``) from ``origin`` along ``heading``."""
    origin = np.zeros(3) if origin is None else origin
    s = np.linspace(0.0, length, rings)[:, None]
    blade = np.array([[-width / 2, -0.01], [width / 2, -0.01], [width / 2, depth], [-width / 2, depth]])
    return Chain(
        origin + s * heading,
        np.tile(normal, (rings, 1)),
        np.tile(heading, (rings, 1)),
        np.tile(blade, (rings, 1, 1)),
        start=start,
        end=end,
    )


def test_chains_of_no_length_are_dropped_and_their_nodes_joined() -> None:
    x, z = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    arriving = straight_chain(3, 100, x, 1.0, z)
    # A section turning in place (the walk round a cube's corner): far shorter than it is wide.
    turning = straight_chain(100, 200, x, 1e-4 * DEGENERATE_SHARE, z, origin=np.array([1.0, 0, 0]))
    leaving = straight_chain(200, 7, x, 1.0, z, origin=np.array([1.0, 0, 0]))
    at_boundary = straight_chain(7, -1, x, 1e-9, z, origin=np.array([2.0, 0, 0]))
    kept = contracted([arriving, turning, leaving, at_boundary])
    assert [(c.start, c.end) for c in kept] == [(3, 100), (100, 7)]
    assert contracted([arriving, leaving]) == [arriving, leaving]


def test_tubes_that_lean_into_each_other_are_trimmed_where_their_depths_part() -> None:
    # Two blades leave a node 3 degrees apart, one leaning 10 degrees towards the other: their
    # skeletons part within a blade width or two, their deep edges only at the far end.
    lean = np.radians(10.0)
    along = np.array([1.0, 0, 0])
    beside = np.array([np.cos(np.radians(3.0)), np.sin(np.radians(3.0)), 0.0])
    leaning = straight_chain(0, 1, along, 1.0, np.array([0.0, -np.sin(lean), np.cos(lean)]))
    upright = straight_chain(0, 2, beside, 1.0, np.array([0.0, 0.0, 1.0]))
    assert trim_distance([End(0, True), End(1, True)], [leaning, upright]) > 0.9
    # Upright, the same two part where their widths (and the spines' spacing) let them.
    upright_too = straight_chain(0, 1, along, 1.0, np.array([0.0, 0.0, 1.0]))
    assert trim_distance([End(0, True), End(1, True)], [upright_too, upright]) < 0.5


@pytest.mark.parametrize(
    "turned, at_start, at_end", [(110.0, True, False), (110.0, False, True), (110.0, True, True), (50.0, True, True)]
)
def test_an_end_normal_far_off_its_neighbours_takes_its_neighbours(turned: float, at_start: bool, at_end: bool) -> None:
    """A node on a tip: every chain there starts from one vertex normal, which can be 110 degrees
    off a chain's next normal once resampling has merged its first vertices (the bunny's lowest
    vertex); a deep blade pitched that far over one segment folds into itself."""
    x, z = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    chain = straight_chain(0, 1, x, 1.0, z)
    angle = np.radians(turned)
    normals, directions = chain.normals.copy(), chain.directions.copy()
    # Pitched away from the chain: the end ring's depth hangs back over its neighbour's.
    for flag, end, sign in ((at_start, 0, -1.0), (at_end, -1, 1.0)):
        if flag:
            normals[end] = [sign * np.sin(angle), 0.0, np.cos(angle)]
            directions[end] = [np.cos(angle), 0.0, -sign * np.sin(angle)]
    chain = replace(chain, normals=normals, directions=directions)
    settled = ends_on_own_side(chain)
    if turned > SHARP_TURN:
        folded = tube_mesh(chain)
        assert len(crossing_pairs(folded.vertices, folded.faces).pairs) > 0
        assert np.allclose(settled.normals, z) and np.allclose(settled.directions, x)
        tube = tube_mesh(settled)
        assert len(crossing_pairs(tube.vertices, tube.faces).pairs) == 0
    else:
        assert settled is chain  # a turn a section can follow stays


def test_a_loop_has_no_ends_to_turn() -> None:
    x, z = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    loop = replace(straight_chain(0, 0, x, 1.0, z), loop=True)
    normals = loop.normals.copy()
    normals[0] = [0.0, 1.0, 0.0]
    loop = replace(loop, normals=normals)
    assert ends_on_own_side(loop) is loop


@pytest.mark.parametrize("shift", [0.05, -0.004, 0.0])
def test_releveling_moves_what_is_below_the_surface_and_keeps_the_lid(shift: float) -> None:
    """A carrier's gap re-measured down a turned normal: the section below the object's surface
    follows it (depth measured from the surface), the lid's top stays above the carrier."""
    x, z = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    level = 0.005
    chain = straight_chain(0, 1, x, 1.0, z)
    chain = replace(chain, sections=chain.sections + [0.0, level], levels=np.full(len(chain.points), level))
    moved = releveled(chain, chain.levels + shift)
    v_old, v_new = chain.sections[..., 1], moved.sections[..., 1]
    assert np.allclose(moved.levels, level + shift)
    assert np.allclose(v_new.min(axis=1), v_old.min(axis=1))  # the lid's top
    assert np.allclose(v_new.max(axis=1), v_old.max(axis=1) + shift)  # the bottom, as deep below the surface
    assert np.array_equal(np.argsort(v_new, axis=1, kind="stable"), np.argsort(v_old, axis=1, kind="stable"))
    assert np.array_equal(moved.sections[..., 0], chain.sections[..., 0])
    tube = tube_mesh(moved)
    assert len(crossing_pairs(tube.vertices, tube.faces).pairs) == 0


def test_the_surface_can_not_rise_over_the_lid() -> None:
    x, z = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    chain = straight_chain(0, 1, x, 1.0, z)
    chain = replace(chain, sections=chain.sections + [0.0, 0.02], levels=np.full(len(chain.points), 0.02))
    top = chain.sections[..., 1].min(axis=1)  # 0.01 below the carrier: a lid not raised
    moved = releveled(chain, np.zeros(len(chain.points)))
    assert (moved.levels > top).all()
    assert np.allclose(moved.sections[..., 1].min(axis=1), top)


@pytest.mark.parametrize("loop", [False, True])
def test_the_surface_trace_runs_inside_the_tube_at_the_surface(loop: bool) -> None:
    """Points at the middle of each section, on the object's surface (``levels`` below the
    chain), at most ``spacing`` apart and never on a ring."""
    z = np.array([0, 0, 1.0])
    angles = np.linspace(0.0, 2 * np.pi, 13)[:-1] if loop else np.linspace(0.0, 1.5, 7)
    points = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(len(angles))])
    headings = np.column_stack([-np.sin(angles), np.cos(angles), np.zeros(len(angles))])
    blade = np.array([[0.01, 0.0], [0.03, 0.0], [0.03, 0.3], [0.01, 0.3]])  # off-centre: u from 0.01 to 0.03
    chain = Chain(
        points,
        np.tile(z, (len(points), 1)),
        headings,
        np.tile(blade, (len(points), 1, 1)),
        loop=loop,
        start=0,
        end=0 if loop else 1,
        levels=np.full(len(points), 0.002),
    )
    trace, normals, spans = chain.surface_trace(0.01)
    steps = np.linalg.norm(np.diff(trace, axis=0), axis=1)
    assert steps.max() <= 0.0101 and np.allclose(normals, z)
    assert np.allclose(np.linalg.norm(spans, axis=1), 0.02)  # its width where it crosses the surface
    assert np.allclose(trace[:, 2], -0.002)
    # u = 0.02 to the left of travel: radius 1 - 0.02, shrunk a little by the chords.
    radius = np.linalg.norm(trace[:, :2], axis=1)
    assert (radius < 0.98 + 1e-9).all() and (radius > 0.98 * np.cos(np.pi / 12) - 1e-9).all()
    length = (2 * np.pi if loop else 1.5) * 0.98
    assert len(trace) >= length / 0.01 * 0.95
    assert np.min(np.linalg.norm(trace[:, None] - (points * 0.98)[None], axis=2)) > 1e-4  # midpoints, not rings


def walled_section(width: float, top: float, depth: float, per_wall: int) -> np.ndarray:
    """``(2 per_wall, 2)`` a box section ``width`` wide from ``v = top`` to ``depth``, counter-clockwise:
    down its right wall, up its left."""
    down = np.linspace(top, depth, per_wall)
    return np.concatenate(
        [np.column_stack([np.full(per_wall, width / 2), down]), np.column_stack([np.full(per_wall, -width / 2), down[::-1]])]
    )


def rolled_blade(roll_degrees: float, width: float, depth: float = 0.3, rings: int = 4, per_wall: int = 8) -> Chain:
    """A straight chain along x of a thin blade ``width`` wide and ``depth`` deep (each wall
    sampled at ``per_wall`` points), every ring rolled ``roll_degrees`` about x from the last."""
    blade = walled_section(width, -0.01, depth, per_wall)
    angles = np.radians(roll_degrees) * np.arange(rings)
    normals = np.column_stack([np.zeros(rings), -np.sin(angles), np.cos(angles)])
    heading = np.array([1.0, 0.0, 0.0])
    points = np.outer(np.linspace(0.0, 0.2, rings), heading)
    return Chain(points, normals, np.tile(heading, (rings, 1)), np.tile(blade, (rings, 1, 1)), start=0, end=1)


@pytest.mark.parametrize("roll", [-10.0, -2.0, -0.5, 0.5, 2.0, 10.0])
@pytest.mark.parametrize("aspect", [50.0, 500.0])
def test_a_thin_blade_rolled_between_rings_does_not_cross_itself(roll: float, aspect: float) -> None:
    """Rings of a blade up to 500 times deeper than wide (the glass templates' blades) rolled
    against each other either way: the two walls' quads are split the same way in depth, so
    their triangles stay a blade's width apart. Split by outline order, they slanted opposite
    ways and the 1:500 blade crossed itself at -2 and -10 degrees."""
    chain = rolled_blade(roll, 0.3 / aspect)
    tube = tube_mesh(chain)
    assert crossing_pairs(tube.vertices, tube.faces).valid
    # Still the tube of the chain: closed, outward, every ring's points used.
    assert tube_solid(tube.vertices, tube.faces).volume() > 0
    assert len(np.unique(tube.faces)) == len(tube.vertices)


def set_back_blade(rolls: dict[int, float], rings: int = 8, aspect: float = 370.0, loop: bool = False) -> Chain:
    """A straight chain along x (a circle in the xy plane for a loop) of a blade ``aspect``
    times deeper than wide, its frame rolled ``rolls[k]`` degrees about the travel over segment
    ``k`` and not at all elsewhere: a frame set back onto the surface normal in one step."""
    depth = 0.3
    blade = walled_section(depth / aspect, -0.01, depth, 8)
    steps = np.zeros(rings)
    for segment, degrees in rolls.items():
        steps[segment + 1 :] += np.radians(degrees)
    if loop:
        around = np.linspace(0.0, 2 * np.pi, rings, endpoint=False)
        points = 0.5 * np.column_stack([np.cos(around), np.sin(around), np.zeros(rings)])
        headings = np.column_stack([-np.sin(around), np.cos(around), np.zeros(rings)])
    else:
        points = np.outer(np.linspace(0.0, 0.35, rings), [1.0, 0.0, 0.0])
        headings = np.tile([1.0, 0.0, 0.0], (rings, 1))
    up = np.tile([0.0, 0.0, 1.0], (rings, 1))
    side = np.cross(headings, up)
    normals = np.cos(steps)[:, None] * up + np.sin(steps)[:, None] * side
    return Chain(points, normals, headings, np.tile(blade, (rings, 1, 1)), loop=loop, start=0, end=0 if loop else 1)


@pytest.mark.parametrize("roll", [91.8, -90.6, 150.0])
def test_a_frame_set_back_in_one_step_is_cut_there(roll: float) -> None:
    """steady_frames sets a thin blade's frame back onto the surface normal in one step once it has
    drifted a right angle off it: the strip over that step joined rings rolled ~90 degrees and
    crossed itself (camel, glass/star at the hoof: 177 of 178 crossing pairs). Cut there, the
    piece before keeps the frame it arrived with, the piece after starts set back, and the two are
    united like an n-ary node's tubes."""
    chain = set_back_blade({3: roll})
    whole = tube_mesh(chain)
    assert not crossing_pairs(whole.vertices, whole.faces).valid
    pieces = split_at_rolls(chain, 100)
    assert len(pieces) == 2
    first, second = pieces
    assert np.array_equal(np.concatenate([first.points, second.points[1:]]), chain.points)
    assert (first.start, first.end, second.start, second.end) == (0, 100, 100, 1)
    assert np.allclose(first.normals, chain.normals[0])  # up to the cut vertex the frame it arrived with
    assert np.array_equal(second.normals, chain.normals[4:]) and np.array_equal(second.normals[0], chain.normals[4])
    assert all(np.abs(segment_rolls(piece)).max() < 1e-9 for piece in pieces)
    assert_united(pieces)


def assert_united(pieces: list[Chain]) -> CarvingVolume:
    """The pieces' joined volume crosses nowhere by the independent check, is a valid solid for
    manifold3d, and holds less than their tubes apart (their overlap counted once) and more than
    the largest."""
    volume = joined_volume(pieces)
    assert crossing_pairs(volume.vertices, volume.faces, volume.parts).valid
    cutter = tube_solid(volume.vertices, volume.faces)
    assert cutter.status() == manifold3d.Error.NoError
    tubes = [tube_mesh(piece) for piece in pieces]
    assert (
        max(signed_volume(t.vertices, t.faces) for t in tubes)
        < cutter.volume()
        < sum(signed_volume(t.vertices, t.faces) for t in tubes)
    )
    return volume


@pytest.mark.parametrize("rolls", [{}, {3: 0.04}, {3: ROLL_CUT - 1.0}, {1: -ROLL_CUT + 1.0, 5: ROLL_CUT - 1.0}])
def test_a_frame_that_rolls_less_than_the_cut_is_one_piece(rolls: dict[int, float]) -> None:
    chain = set_back_blade(rolls)
    (piece,) = split_at_rolls(chain, 100)
    assert piece is chain


def test_a_roll_over_the_last_segment_is_not_a_cut() -> None:
    """Rolled over its last segment the chain is not cut (no piece of one vertex): its last ring
    takes the frame it arrived with."""
    chain = set_back_blade({6: 90.0})
    (piece,) = split_at_rolls(chain, 100)
    assert (piece.start, piece.end) == (0, 1)
    assert np.allclose(piece.normals, chain.normals[0])
    assert np.array_equal(piece.points, chain.points)


def test_a_loop_set_back_in_one_step_is_opened_and_cut() -> None:
    """A loop whose frame rolls over two segments (there, and back over the closing segment):
    opened after the closing one, cut after the other; no piece rolls any more."""
    chain = set_back_blade({2: 90.0}, rings=12, loop=True)
    assert np.abs(segment_rolls(chain)).max() > ROLL_CUT  # and the closing segment rolls back
    pieces = split_at_rolls(chain, 100)
    assert len(pieces) == 2 and not any(piece.loop for piece in pieces)
    assert (pieces[0].start, pieces[0].end, pieces[1].start, pieces[1].end) == (100, 101, 101, 100)
    assert all(np.abs(segment_rolls(piece)).max() < 1e-9 for piece in pieces)
    volume = joined_volume(pieces)
    assert crossing_pairs(volume.vertices, volume.faces, volume.parts).valid


def wound_chain(
    turns: float, rise: float, rings: int = 90, radius: float = 0.05, width: float = 0.006, depth: float = 0.004
) -> Chain:
    """A chain winding ``turns`` times round the z axis on a cylinder of ``radius``, rising
    ``rise`` a turn: a crack round a leg. Sections are boxes ``width`` wide, ``depth`` deep."""
    box = walled_section(width, -0.001, depth, 6)
    angles = np.linspace(0.0, 2 * np.pi * turns, rings)
    normals = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(rings)])
    points = np.column_stack([radius * normals[:, :2], rise * angles / (2 * np.pi)])
    tangents = np.column_stack([-np.sin(angles), np.cos(angles), np.full(rings, rise / (2 * np.pi * radius))])
    directions = tangents / np.linalg.norm(tangents, axis=1, keepdims=True)
    return Chain(points, normals, directions, np.tile(box, (rings, 1, 1)), start=0, end=1)


def test_a_crack_winding_back_beside_itself_is_cut_into_pieces_that_are_united() -> None:
    """clay/network at the camel's hoof wound round the leg and came back beside its own path: its
    one tube crossed itself (122 triangle pairs). Cut where it returns, its pieces are tubes of
    their own, united where they come close (here the junction at the cut reaches round to the
    return: its trim distance covers all spines of the pieces that come close), and the carving
    volume crosses nowhere."""
    chain = wound_chain(turns=1.2, rise=0.003)  # a turn up, half a width: the passes overlap
    whole = tube_mesh(chain)
    assert not crossing_pairs(whole.vertices, whole.faces).valid
    pieces = split_where_it_returns(chain, 100)
    assert len(pieces) >= 2
    # The same vertices in the same order, each cut vertex shared by the pieces it ends and starts.
    assert np.array_equal(np.concatenate([pieces[0].points] + [p.points[1:] for p in pieces[1:]]), chain.points)
    assert [p.start for p in pieces] == [0] + list(range(100, 100 + len(pieces) - 1))
    assert [p.end for p in pieces] == list(range(100, 100 + len(pieces) - 1)) + [1]
    assert assert_united(pieces).fallbacks == 0


@pytest.mark.parametrize("turns, rise", [(1.2, 0.02), (0.8, 0.003)])
def test_a_crack_that_does_not_come_back_beside_itself_is_not_cut(turns: float, rise: float) -> None:
    """A turn up by three widths and more, or less than a turn round: the tube never meets itself."""
    chain = wound_chain(turns, rise)
    whole = tube_mesh(chain)
    assert crossing_pairs(whole.vertices, whole.faces).valid
    assert split_where_it_returns(chain, 100) == [chain]


def test_a_loop_that_returns_is_opened_and_cut() -> None:
    """A closed loop that comes back beside itself part way (a figure of a turn and a bit, closed):
    opened where the return starts, then cut between the passes."""
    chain = replace(wound_chain(turns=1.2, rise=0.003), loop=True, start=5, end=5)
    pieces = split_where_it_returns(chain, 100)
    assert len(pieces) >= 2 and not any(p.loop for p in pieces)
    volume = joined_volume(pieces)
    assert crossing_pairs(volume.vertices, volume.faces, volume.parts).valid


def pitched_blade(pitch_degrees: float, rings: int = 8, step: float = 0.01, depth: float = 0.3, width: float = 0.02) -> Chain:
    """A blade ``depth`` deep swept along a path that pitches ``pitch_degrees`` a ring about the
    binormal (y): where ``depth * sin(pitch)`` exceeds ``step`` its deep points go backwards and
    the tube folds (the camel's glass/star clusters: rings 6e-7 apart pitching 1-2 degrees each)."""
    angles = np.radians(pitch_degrees) * np.arange(rings)
    directions = np.column_stack([np.cos(angles), np.zeros(rings), -np.sin(angles)])
    normals = np.column_stack([np.sin(angles), np.zeros(rings), np.cos(angles)])
    points = np.concatenate([[np.zeros(3)], np.cumsum(step * directions[:-1], axis=0)])
    blade = walled_section(width, -0.01, depth, 6)
    return Chain(points, normals, directions, np.tile(blade, (rings, 1, 1)), start=0, end=1)


@pytest.mark.parametrize("pitch", [10.0, 25.0])
def test_a_sweep_that_folds_is_built_from_the_hulls_of_its_steps(pitch: float) -> None:
    """The deep points of a blade pitching faster than it advances run backwards: its tube
    crosses itself (a Boolean engine then answers wrongly, silently). Detected, the chain is the
    union of the convex hulls of its steps: a valid solid holding every section."""
    chain = pitched_blade(pitch)
    tube = tube_mesh(chain)
    assert len(crossing_pairs(tube.vertices, tube.faces).pairs) > 0
    assert folding_chains([chain]) == {0}
    volume = joined_volume([chain])
    assert volume.hulled == 1
    report = crossing_pairs(volume.vertices, volume.faces, volume.parts)
    assert report.valid and tube_solid(volume.vertices, volume.faces).status() == manifold3d.Error.NoError
    assert unclosed_parts(volume.faces, len(volume.vertices), volume.parts) == []
    # Every section's middle (half way down, between the walls) is inside, once.
    middles = chain.points - 0.5 * 0.3 * chain.normals
    assert np.allclose(winding_numbers(volume.vertices, volume.faces, middles), 1.0, atol=1e-6)


@pytest.mark.parametrize("pitch", [0.0, 1.0])
def test_a_sweep_that_does_not_fold_keeps_its_tube(pitch: float) -> None:
    chain = pitched_blade(pitch)
    assert folding_chains([chain]) == set()
    volume = joined_volume([chain])
    assert volume.hulled == 0
    tube = tube_mesh(chain)
    assert np.array_equal(volume.vertices, tube.vertices) and np.array_equal(volume.faces, tube.faces)


def test_the_hulls_of_a_straight_sweep_are_its_tube() -> None:
    """For a convex section each step's hull is the sweep between its two rings: the hulls'
    union holds exactly the tube's volume (flat ends; an end volume's rings are not planar)."""
    chain = pitched_blade(0.0)
    tube = tube_mesh(chain, "flat", "flat")
    hulls = hull_tube(chain, "flat", "flat")
    assert abs(signed_volume(hulls.vertices, hulls.faces) / signed_volume(tube.vertices, tube.faces) - 1) < 1e-9
    assert crossing_pairs(hulls.vertices, hulls.faces).valid


@pytest.mark.parametrize("turn, suspect", [(TURN_CHECK + 5.0, True), (TURN_CHECK - 20.0, False)])
def test_a_chain_turning_sharply_is_checked(turn: float, suspect: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """A chain whose direction turns more than TURN_CHECK between two vertices is checked exactly
    even with its rings in order (a 3-vertex clay/mud chain on the camel turned 48 degrees and
    crossed itself); one turning less, with its rings in order, is not."""
    angles = np.radians([0.0, 0.0, turn])
    directions = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(3)])
    points = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]])
    chain = Chain(
        points,
        np.tile([0.0, 0, 1], (3, 1)),
        directions,
        np.tile(walled_section(0.01, -0.002, 0.02, 4), (3, 1, 1)),
        start=0,
        end=1,
    )
    checked = []
    real = cutter_folding.crossing_pairs
    monkeypatch.setattr(cutter_folding, "crossing_pairs", lambda *a: checked.append(1) or real(*a))
    assert folding_chains([chain]) == set()
    assert bool(checked) == suspect


def test_a_fold_verdict_is_kept_in_the_sweep_cache(monkeypatch: pytest.MonkeyPatch) -> None:
    """A growing crack's chains that stopped changing are not checked again each frame."""
    cache = SweepCache()
    chain = pitched_blade(25.0)
    assert folding_chains([chain], cache) == {0}
    monkeypatch.setattr(cutter_folding, "crossing_pairs", lambda *a: pytest.fail("checked again"))
    assert folding_chains([chain], cache) == {0}


def test_a_union_that_is_not_a_valid_solid_is_refused() -> None:
    """Every union of the carving volume (junctions, hulls, the whole-tube fallback) goes through
    one check: an invalid result names what was united."""
    from pipeline.errors import VolumeError
    from pipeline.geometry.cutter.solid import union_mesh

    open_triangle = manifold3d.Manifold(manifold3d.Mesh64(np.eye(3), np.array([[0, 1, 2]], dtype=np.uint64)))
    assert open_triangle.status() != manifold3d.Error.NoError
    with pytest.raises(VolumeError, match="the junction of 1 tube pieces is not a valid solid"):
        union_mesh([open_triangle], "the junction of 1 tube pieces")


def hollow_section(points_per_wall: int = 8, width: float = 0.02, depth: float = 0.1) -> np.ndarray:
    """``(2 k + 1, 2)`` a crack section whose walls bow inwards (a cusp, like the stone and wood
    profiles: their hulls are 7-16 % larger than they are), counter-clockwise from the lid's left end."""
    v = np.linspace(0.0, depth, points_per_wall + 1)[:-1]
    u = 0.5 * width * (1.0 - v / depth) ** 2
    left = np.column_stack([-u, v])  # down the left wall (v grows downwards)
    right = np.column_stack([u, v])[::-1]  # up the right wall
    section = np.concatenate([left, [[0.0, depth]], right])
    # Counter-clockwise in (u, v) as the chains store them.
    return section if polygon_area(section) > 0 else section[::-1]


def polygon_area(polygon: np.ndarray) -> float:
    """Signed area of a polygon ``(k, 2)``, positive counter-clockwise."""
    return 0.5 * float(np.sum(polygon[:, 0] * np.roll(polygon[:, 1], -1) - np.roll(polygon[:, 0], -1) * polygon[:, 1]))


@pytest.mark.parametrize(
    "section",
    [
        hollow_section(),
        hollow_section(3),
        np.array([[0.0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]]),  # an L
    ],
    ids=["cusp", "coarse-cusp", "L"],
)
def test_a_hollow_section_is_split_into_convex_pieces_that_tile_it(section: np.ndarray) -> None:
    pieces = convex_pieces(section)
    assert len(pieces) > 1
    for piece in pieces:
        turns = np.diff(section[np.append(piece, piece[:2])], axis=0)
        assert np.all(turns[:-1, 0] * turns[1:, 1] - turns[:-1, 1] * turns[1:, 0] >= -1e-12)
    assert sum(polygon_area(section[piece]) for piece in pieces) == pytest.approx(polygon_area(section), rel=1e-12)
    assert set(np.concatenate(pieces).tolist()) == set(range(len(section)))


def test_a_convex_section_is_one_piece() -> None:
    section = walled_section(0.02, -0.01, 0.3, 6)
    pieces = convex_pieces(section)
    assert len(pieces) == 1 and np.array_equal(pieces[0], np.arange(len(section)))


def test_the_hulls_of_a_straight_sweep_of_a_hollow_section_are_its_tube() -> None:
    """Hulls of the whole section would fill its hollows (49 % more area for this cusp); hulls of
    its convex pieces hold exactly the tube's volume."""
    section = hollow_section()
    rings = 6
    heading = np.array([1.0, 0.0, 0.0])
    chain = Chain(
        np.outer(np.linspace(0.0, 0.1, rings), heading),
        np.tile([0.0, 0, 1], (rings, 1)),
        np.tile(heading, (rings, 1)),
        np.tile(section, (rings, 1, 1)),
        start=0,
        end=1,
    )
    tube = tube_mesh(chain, "flat", "flat")
    hulls = hull_tube(chain, "flat", "flat")
    assert abs(signed_volume(hulls.vertices, hulls.faces) / signed_volume(tube.vertices, tube.faces) - 1) < 1e-9
    assert crossing_pairs(hulls.vertices, hulls.faces).valid


# --- leaned sections (issue 36: roll) ---------------------------------------------------------


def leaned_blade_chain(degrees: float, aspect: float = 400.0, rings: int = 6, turn: float = 0.0) -> Chain:
    """A chain along x (turning ``turn`` degrees in the tangent plane over its length) of a blade
    ``aspect`` times deeper than wide, each section sheared ``u -> u + v tan(degrees)``."""
    depth = 0.3
    blade = walled_section(depth / aspect, -0.02, depth, 8) @ np.array([[1.0, 0.0], [np.tan(np.radians(degrees)), 1.0]])
    angles = np.radians(turn) * np.linspace(0.0, 1.0, rings)
    radius = 1.0 if turn else np.inf
    if turn:
        points = radius * np.column_stack([np.sin(angles), 1.0 - np.cos(angles), np.zeros(rings)])
    else:
        points = np.outer(np.linspace(0.0, 1.0, rings), [1.0, 0.0, 0.0])
    headings = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(rings)])
    return Chain(points, np.tile([0.0, 0.0, 1.0], (rings, 1)), headings, np.tile(blade, (rings, 1, 1)), start=0, end=1)


@pytest.mark.parametrize("section", [walled_section(0.3 / 400, -0.02, 0.3, 8), V_PROFILE.resample(16)])
def test_an_upright_section_keeps_the_papers_axis(section: np.ndarray) -> None:
    """Upright and symmetric (a glass blade, the V): lean 0 exactly, so its end volume and lid are
    the paper's, bit for bit."""
    assert fold_lean(section) == 0.0
    assert axis_leans(np.stack([section, section * 2.0])).tolist() == [0.0, 0.0]


@given(degrees=st.floats(-40.0, 40.0).filter(lambda d: abs(d) > 0.5), aspect=st.sampled_from([20.0, 400.0]))
@settings(max_examples=30, deadline=None)
def test_a_leaned_blade_has_its_lean_as_its_axis(degrees: float, aspect: float) -> None:
    """Its lean exactly, once the lean takes its deep end more than its own width off the upright
    axis (the axis then leaves the blade); the upright axis while it stays inside."""
    section = leaned_blade_chain(degrees, aspect).sections[0]
    lean = np.tan(np.radians(degrees))
    height, width = 0.32, 0.3 / aspect
    if abs(lean) * height > 1.001 * width:
        assert fold_lean(section) == pytest.approx(lean, rel=1e-9)
    elif abs(lean) * height < 0.999 * width:
        assert fold_lean(section) == 0.0


@pytest.mark.parametrize("degrees", [-14.0, 6.0, 18.0, 30.0])
@pytest.mark.parametrize("turn", [0.0, 40.0])
def test_a_leaned_blades_end_volumes_do_not_cross(degrees: float, turn: float, monkeypatch: pytest.MonkeyPatch) -> None:
    """The end volume folds a leaned blade about its own mid-line. Folded about the vertex's normal
    (the paper's upright axis), the fold cuts the blade obliquely and its strips cross."""
    chain = leaned_blade_chain(degrees, turn=turn)
    tube = tube_mesh(chain)
    assert tube.faces.shape[0] > 0 and crossing_pairs(tube.vertices, tube.faces).valid
    assert tube_solid(tube.vertices, tube.faces).volume() > 0
    monkeypatch.setattr(tubes, "fold_lean", lambda section: 0.0)
    upright_fold = tube_mesh(chain)
    assert not crossing_pairs(upright_fold.vertices, upright_fold.faces).valid


@pytest.mark.parametrize("degrees", [-18.0, 14.0])
def test_a_leaned_blade_is_raised_along_its_axis(degrees: float) -> None:
    """Raised to clear the surface, a leaned blade's part above it is stretched along the lean: one
    straight axis runs inside the whole blade (the end volume folds about it)."""
    sections = leaned_blade_chain(degrees).sections
    lifted = raised(sections, np.full(len(sections), 0.2))
    assert lifted[..., 1].min() == pytest.approx(-0.2)
    assert axis_leans(lifted) == pytest.approx(np.tan(np.radians(degrees)), rel=1e-9)
    below = sections[..., 1] >= 0
    assert np.array_equal(lifted[below], sections[below])


@pytest.mark.parametrize("degrees", [-14.0, 18.0])
def test_the_surface_trace_of_a_leaned_blade_runs_down_its_slit(degrees: float) -> None:
    """Where a leaned blade crosses the surface (not the middle of its whole extent, half its depth
    down the lean), and looking down its axis: every point below on that line is in the blade."""
    chain = leaned_blade_chain(degrees)
    trace, axes, spans = chain.surface_trace(0.05)
    assert np.allclose(trace[:, 2], 0.0) and np.allclose(np.abs(trace[:, 1]), 0.0, atol=1e-12)
    lean = np.tan(np.radians(degrees))
    assert np.allclose(axes, np.array([0.0, -lean, 1.0]) / np.hypot(1.0, lean))  # binormal n x d = +y
    vertices, faces = chain_tube(chain)
    along = trace[1:-1][:, None] - np.linspace(-0.01, 0.25, 12)[None, :, None] * axes[1:-1][:, None]
    assert (winding_numbers(vertices, faces, along.reshape(-1, 3)) > 0.5).all()
    assert np.allclose(np.linalg.norm(spans, axis=1), 0.3 / 400)
