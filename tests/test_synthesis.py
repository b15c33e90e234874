"""Synthesis: generators, perturbing, smoothing, recipes; seeded determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.crack.atlas import template_to_toml
from pipeline.crack.pattern import CrackPattern, LayoutGraph
from pipeline.crack.synthesis import (
    GENERATORS,
    MATERIAL_STYLES,
    assign_profiles,
    branching,
    coarse,
    fibre_cracks,
    network,
    perturb,
    radial_star,
    smooth,
    synthesize,
)
from pipeline.errors import SynthesisError

RECIPE = {
    "name": "t",
    "material": "glass",
    "seed": 5,
    "generator": "radial_star",
    "parameters": {"radial_count": 6, "ring_count": 2},
    "steps": [{"op": "perturb", "subdivisions": 1}, {"op": "smooth", "iterations": 1}],
}


@pytest.mark.parametrize("generator", sorted(set(GENERATORS) - {"coarse"}))
def test_same_seed_same_pattern_bit_for_bit(generator: str) -> None:
    first, second = GENERATORS[generator](seed=42), GENERATORS[generator](seed=42)
    assert first.positions.tobytes() == second.positions.tobytes()
    assert first.edges.tobytes() == second.edges.tobytes()
    assert GENERATORS[generator](seed=43).positions.tobytes() != first.positions.tobytes()


def test_same_recipe_same_file_bytes() -> None:
    assert template_to_toml(synthesize(RECIPE)) == template_to_toml(synthesize(dict(RECIPE)))
    assert template_to_toml(synthesize({**RECIPE, "seed": 6})) != template_to_toml(synthesize(RECIPE))


@pytest.mark.parametrize("radial_count", [3, 8, 17])
def test_radial_count_is_the_number_of_spokes(radial_count: int) -> None:
    pattern = CrackPattern.from_layout(radial_star(radial_count=radial_count, ring_count=0, seed=1))
    assert pattern.degrees[0] == radial_count
    assert int(np.sum(pattern.degrees == 1)) == radial_count  # one tip per spoke
    assert not pattern.has_cycles


def test_rings_are_cycles_at_the_ring_spacing() -> None:
    layout = radial_star(radial_count=10, ring_count=3, ring_spacing=0.25, ring_completeness=1.0, jaggedness=0.0, seed=2)
    pattern = CrackPattern.from_layout(layout)
    assert pattern.has_cycles
    ring_nodes = np.flatnonzero(pattern.degrees > 2)
    ring_nodes = ring_nodes[ring_nodes != 0]
    radii = np.linalg.norm(layout.positions[ring_nodes], axis=1)
    # Every branching node sits on a ring: near a multiple of the spacing (within jitter).
    assert np.all(np.abs(radii / 0.25 - np.round(radii / 0.25)) < 0.4)
    more = CrackPattern.from_layout(radial_star(radial_count=10, ring_count=3, ring_completeness=0.3, seed=2))
    assert sum(a.closing for a in more.arcs) < sum(a.closing for a in pattern.arcs)


def test_zero_jaggedness_gives_straight_spokes() -> None:
    layout = radial_star(radial_count=4, ring_count=0, jaggedness=0.0, seed=3)
    pattern = CrackPattern.from_layout(layout)
    turns = [abs(a.angle) for a in pattern.arcs if a.tail != 0]
    assert max(turns) < 1e-12
    rough = CrackPattern.from_layout(radial_star(radial_count=4, ring_count=0, jaggedness=0.8, seed=3))
    assert max(abs(a.angle) for a in rough.arcs if a.tail != 0) > 0.1


@pytest.mark.parametrize("segment_length", [0.02, 0.05])
def test_segment_length_bounds_arc_lengths(segment_length: float) -> None:
    pattern = CrackPattern.from_layout(radial_star(ring_count=0, jaggedness=0.0, segment_length=segment_length, seed=1))
    assert max(a.length for a in pattern.arcs) <= segment_length * 1.0001


@pytest.mark.parametrize("fibre_angle", [0.0, 30.0, 90.0])
def test_fibre_cracks_follow_the_fibre(fibre_angle: float) -> None:
    layout = fibre_cracks(crack_count=5, fibre_angle=fibre_angle, seed=4)
    centred = layout.positions - layout.positions.mean(axis=0)
    principal = np.linalg.svd(centred, full_matrices=False)[2][0]
    expected = np.array([math.cos(math.radians(fibre_angle)), math.sin(math.radians(fibre_angle))])
    assert abs(principal @ expected) > 0.98


def test_fibre_crack_count() -> None:
    one = CrackPattern.from_layout(fibre_cracks(crack_count=1, seed=1))
    assert int(np.sum(one.degrees == 1)) == 2 and int(np.sum(one.degrees > 2)) == 0
    five = CrackPattern.from_layout(fibre_cracks(crack_count=5, seed=1))
    assert int(np.sum(five.degrees > 2)) == 4  # one bridge per extra crack


def test_branching_parameters() -> None:
    pattern = CrackPattern.from_layout(branching(branch_count=4, generations=0, seed=1))
    assert pattern.degrees[0] == 4 and int(np.sum(pattern.degrees[1:] > 2)) == 0
    forked = CrackPattern.from_layout(branching(branch_count=4, generations=3, branch_probability=0.3, seed=1))
    assert int(np.sum(forked.degrees > 2)) > 1
    assert forked.node_count > pattern.node_count


def test_network_has_cells() -> None:
    small = CrackPattern.from_layout(network(cell_count=10, seed=1))
    large = CrackPattern.from_layout(network(cell_count=60, seed=1))
    assert small.has_cycles and large.has_cycles
    assert sum(a.closing for a in large.arcs) > sum(a.closing for a in small.arcs)


def test_perturb_inserts_nodes_and_keeps_old_ones() -> None:
    layout = coarse([[0, 0], [1, 0], [1, 1]], [[0, 1], [1, 2]])
    doubled = perturb(layout, subdivisions=1, jaggedness=0.3, seed=1)
    assert len(doubled.positions) == 5 and len(doubled.edges) == 4
    np.testing.assert_array_equal(doubled.positions[:3], layout.positions)
    fine = perturb(layout, segment_length=0.1, jaggedness=0.0, seed=1)
    pattern = CrackPattern.from_layout(fine)
    assert max(a.length for a in pattern.arcs) <= 0.1 + 1e-12
    assert pattern.node_count == 21
    # Without jaggedness the new nodes stay on the old edges.
    assert np.all(np.isclose(fine.positions[3:12, 1], 0.0))


def test_smooth_keeps_sharp_corners_and_branch_points() -> None:
    # A gentle zig-zag with one sharp corner (node 3, turning 100 degrees).
    points = [[0, 0], [1, 0.1], [2, 0], [3, 0.1], [3.2, 1.3], [3.4, 2.4]]
    layout = coarse(points, [[i, i + 1] for i in range(5)])
    smoothed = smooth(layout, iterations=2, sharp_angle=60.0)
    kept = smoothed.positions[: len(np.unique(smoothed.edges))]
    assert np.min(np.linalg.norm(smoothed.positions - [3, 0.1], axis=1)) < 1e-12  # sharp corner kept
    assert np.min(np.linalg.norm(smoothed.positions - [1, 0.1], axis=1)) > 1e-3  # gentle corner rounded
    assert len(smoothed.positions) > len(points) and kept is not None
    pattern = CrackPattern.from_layout(smoothed)
    # Smoothing reduces the largest turn at the gentle corners.
    assert (
        max(abs(a.angle) for a in pattern.arcs[:6]) < max(abs(a.angle) for a in CrackPattern.from_layout(layout).arcs[:3]) + 1e-9
    )
    assert smooth(layout, iterations=0) is layout


def test_smooth_rounds_a_ring_without_fixed_nodes() -> None:
    t = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    points = np.column_stack([np.cos(t), np.sin(t)])
    layout = LayoutGraph(points - points[0], [[i, (i + 1) % 8] for i in range(8)])
    pattern = CrackPattern.from_layout(smooth(layout, iterations=2, sharp_angle=90.0))
    assert pattern.has_cycles and pattern.node_count > 8


def test_assign_profiles_tapers_away_from_the_root() -> None:
    pattern = CrackPattern.from_layout(coarse([[0, 0], [1, 0], [2, 0]], [[0, 1], [1, 2]]))
    profiles = assign_profiles(pattern, MATERIAL_STYLES["stone"].profile, taper=0.5)
    widths = [p.curves[0].width for p in profiles]
    assert widths[0] == pytest.approx(MATERIAL_STYLES["stone"].profile.width)
    assert widths[2] == pytest.approx(0.5 * widths[0])
    assert widths[1] == pytest.approx(0.75 * widths[0])


def test_a_seven_thousand_node_pattern_synthesizes() -> None:
    # Size check only; the time is measured by tests/bench/bench_synthesis.py, never asserted.
    recipe = {
        "name": "pane",
        "material": "glass",
        "seed": 1,
        "generator": "radial_star",
        "parameters": {"radial_count": 16, "ring_count": 5, "ring_spacing": 0.17, "segment_length": 0.08, "jaggedness": 0.2},
        "steps": [{"op": "perturb", "segment_length": 0.06, "jaggedness": 0.1}, {"op": "smooth", "iterations": 4}],
    }
    template = synthesize(recipe)
    assert 6000 < template.pattern.node_count < 8000


@pytest.mark.parametrize(
    "function,kwargs,message",
    [
        (radial_star, {"radial_count": 0}, "radial_count"),
        (radial_star, {"radial_count": 2.5}, "radial_count"),
        (radial_star, {"ring_count": -1}, "ring_count"),
        (radial_star, {"ring_spacing": 0.0}, "ring_spacing"),
        (radial_star, {"ring_spacing": 0.05, "segment_length": 0.04}, "ring_spacing: must exceed"),
        (radial_star, {"radius": -1.0}, "radius"),
        (radial_star, {"radius": True}, "radius"),  # a bool is not a number (one check: validation.is_number)
        (radial_star, {"jaggedness": True}, "jaggedness"),
        (branching, {"branch_angle": True}, "branch_angle"),
        (radial_star, {"jaggedness": 1.5}, "jaggedness"),
        (radial_star, {"segment_length": 0.8, "ring_spacing": 2.0}, "segment_length: must be below"),
        (radial_star, {"ring_completeness": 2.0}, "ring_completeness"),
        (fibre_cracks, {"crack_count": 0}, "crack_count"),
        (fibre_cracks, {"length": 0}, "length"),
        (fibre_cracks, {"fibre_angle": float("nan")}, "fibre_angle"),
        (fibre_cracks, {"spacing": -1}, "spacing"),
        (fibre_cracks, {"waviness": 0.5}, "waviness"),
        (fibre_cracks, {"segment_length": 0.5}, "segment_length: must be below"),
        (branching, {"branch_count": 0}, "branch_count"),
        (branching, {"generations": 9}, "generations"),
        (branching, {"branch_probability": -0.1}, "branch_probability"),
        (branching, {"branch_angle": 200}, "branch_angle"),
        (branching, {"length_decay": 0}, "length_decay"),
        (branching, {"segment_length": 0.5}, "segment_length: must be below"),
        (network, {"cell_count": 2}, "cell_count"),
        (network, {"cell_count": 3, "seed": 6}, "cell_count: too few cells"),
        (coarse, {"points": [[0, 0]], "edges": [[0, 1]]}, "points: needs at least 2"),
        (coarse, {"points": [[0, 0], [1, float("inf")]], "edges": [[0, 1]]}, "points: must be finite"),
        (coarse, {"points": [[0, 0], [1, 0]], "edges": []}, "edges: needs at least one"),
        (coarse, {"points": [[0, 0], [1, 0]], "edges": [[0, 4]]}, "edges: node indices"),
    ],
)
def test_bad_generator_parameters_are_rejected(function, kwargs: dict, message: str) -> None:
    with pytest.raises(SynthesisError, match=message):
        function(**kwargs)


def test_bad_perturb_and_smooth_parameters_are_rejected() -> None:
    layout = coarse([[0, 0], [1, 0]], [[0, 1]])
    with pytest.raises(SynthesisError, match="exactly one of"):
        perturb(layout)
    with pytest.raises(SynthesisError, match="subdivisions"):
        perturb(layout, subdivisions=-1)
    with pytest.raises(SynthesisError, match="segment_length"):
        perturb(layout, segment_length=0.0)
    with pytest.raises(SynthesisError, match="iterations"):
        smooth(layout, iterations=-1)
    with pytest.raises(SynthesisError, match="sharp_angle"):
        smooth(layout, sharp_angle=270)
    pattern = CrackPattern.from_layout(layout)
    with pytest.raises(SynthesisError, match="taper"):
        assign_profiles(pattern, MATERIAL_STYLES["stone"].profile, taper=0.0)


def test_perturb_of_a_single_node_is_identity() -> None:
    layout = LayoutGraph(np.zeros((1, 2)), np.zeros((0, 2)))
    assert perturb(layout, subdivisions=2) is layout


@pytest.mark.parametrize(
    "change,message",
    [
        ({"colour": "red"}, "unknown recipe field"),
        ({"material": "glas"}, "unknown material 'glas'"),
        ({"generator": "voronoi"}, "unknown generator 'voronoi'"),
        ({"seed": -3}, "seed"),
        ({"parameters": {"spokes": 3}}, "parameters: .*spokes"),
        ({"parameters": {"radial_count": 0}}, "radial_count"),
        ({"steps": [{"op": "twist"}]}, r"steps\[0\].op: unknown step 'twist'"),
        ({"steps": [{"op": "smooth", "passes": 2}]}, r"steps\[0\]: .*passes"),
        ({"steps": [{"op": "perturb", "subdivisions": -2}]}, r"steps\[0\]\.subdivisions"),
        ({"profile": "jelly"}, "unknown profile 'jelly'"),
    ],
)
def test_bad_recipes_are_rejected_with_their_name(change: dict, message: str) -> None:
    with pytest.raises(SynthesisError, match=rf"recipe .*/t: .*{message}"):
        synthesize({**RECIPE, **change})


def test_recipe_keeps_its_provenance() -> None:
    template = synthesize(RECIPE)
    assert template.synthesis["generator"] == "radial_star" and template.synthesis["seed"] == 5


# --- sections along the pattern: tips, variation, widening (issue 36) -----------------------------


def shaped(**fields):
    """A straight line with a side branch (a junction at x = 0.5), subdivided every 0.05."""
    from pipeline.crack.synthesis import synthesize

    recipe = {
        "name": "shaped",
        "material": "glass",
        "seed": 4,
        "generator": "coarse",
        "parameters": {"points": [[0, 0], [0.5, 0], [1.0, 0], [0.5, 0.5]], "edges": [[0, 1], [1, 2], [1, 3]]},
        "steps": [{"op": "perturb", "segment_length": 0.05, "jaggedness": 0.0}],
        **fields,
    }
    return synthesize(recipe)


def widths(template) -> np.ndarray:
    return np.array([profiles.curves[0].width for profiles in template.profiles])


@pytest.mark.parametrize("length, width", [(0.2, 0.05), (0.3, 0.1), (0.45, 0.5)])
def test_sections_narrow_to_a_hairline_at_the_free_tips(length: float, width: float) -> None:
    plain, tapered = shaped(), shaped(tips={"length": length, "width": width})
    pattern = tapered.pattern
    ratio = widths(tapered) / widths(plain)
    positions = pattern.positions
    # Along the main arc, from the junction (x = 0.5) to the tip (x = 1): non-increasing, the tip's share at the tip.
    main = np.flatnonzero((positions[:, 0] >= 0.5 - 1e-9) & (np.abs(positions[:, 1]) < 1e-9))
    main = main[np.argsort(positions[main, 0])]
    assert np.all(np.diff(ratio[main]) <= 1e-12)
    assert ratio[main[-1]] == pytest.approx(width)
    far = main[positions[main, 0] < 1.0 - length - 1e-9]
    assert np.allclose(ratio[far], 1.0)  # farther from the tip than the length: untouched
    assert ratio[0] == pytest.approx(1.0)  # the root is no tip


def test_the_variation_is_seeded_smooth_and_bounded() -> None:
    plain = widths(shaped())
    first, again = shaped(variation={"amplitude": 0.3, "length": 0.2}), shaped(variation={"amplitude": 0.3, "length": 0.2})
    other = shaped(variation={"amplitude": 0.3, "length": 0.2}, seed=5)
    assert template_to_toml(first) == template_to_toml(again)
    ratio = widths(first) / plain
    assert not np.allclose(ratio, widths(other) / widths(shaped(seed=5)))
    assert np.all(np.abs(ratio - 1.0) <= 0.3 + 1e-12) and np.max(np.abs(ratio - 1.0)) == pytest.approx(0.3)
    # Smooth: neighbours differ far less than the amplitude.
    steps = [abs(ratio[a.tail] - ratio[a.head]) for a in first.pattern.arcs]
    assert max(steps) < 0.3


def test_the_material_sets_the_variations_amplitude() -> None:
    from pipeline.crack.synthesis import MATERIAL_STYLES

    ratio = widths(shaped(variation={})) / widths(shaped())
    assert np.max(np.abs(ratio - 1.0)) == pytest.approx(MATERIAL_STYLES["glass"].variation)
    assert MATERIAL_STYLES["glass"].variation < MATERIAL_STYLES["stone"].variation


def test_junctions_and_the_root_widen() -> None:
    plain, wide = shaped(), shaped(widen={"junctions": 0.5, "root": 1.0})
    ratio = widths(wide) / widths(plain)
    junction = np.flatnonzero(wide.pattern.degrees >= 3)
    assert len(junction) == 1 and ratio[junction[0]] == pytest.approx(1.5)
    assert ratio[0] == pytest.approx(2.0)
    others = np.setdiff1d(np.arange(len(ratio)), np.append(junction, 0))
    assert np.allclose(ratio[others], 1.0)


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"tips": 3}, "tips: must be a table"),
        ({"tips": {"long": 1}}, r"tips: unknown field\(s\) \['long'\]"),
        ({"tips": {"length": -1}}, "tips.length: must be a number >= 0"),
        ({"tips": {"length": 0.2, "width": 0}}, r"tips.width: must lie in \(0, 1\]"),
        ({"variation": {"amplitude": 1.0}}, r"variation.amplitude: must lie in \[0, 1\)"),
        ({"variation": {"length": 0}}, "variation.length: must be a number > 0"),
        ({"widen": {"junctions": 5}}, r"widen.junctions: must lie in \[0, 4\]"),
        ({"widen": {"root": "wide"}}, r"widen.root: must lie in \[0, 4\]"),
        ({"roll": 12}, "roll: must be a table"),
        ({"roll": {"angle": 3}}, r"roll: unknown field\(s\) \['angle'\]"),
        ({"roll": {"amplitude": 50}}, r"roll.amplitude: must lie in \[0, 45\] degrees"),
        ({"roll": {"twist": -91}}, r"roll.twist: must lie in \[-90, 90\] degrees"),
        ({"roll": {"length": 0}}, "roll.length: must be a number > 0"),
    ],
)
def test_a_bad_section_shape_is_named(fields: dict, message: str) -> None:
    with pytest.raises(SynthesisError, match=message):
        shaped(**fields)


# --- sections that lean and twist (issue 36, part 1) ------------------------------------------------


def leans(template) -> np.ndarray:
    """Each node's lean (degrees) of its first profile: how far its blade's centre line turns from
    the depth axis (the deepest points' middle against the top's)."""
    result = []
    for profiles in template.profiles:
        points = profiles.curves[0].points
        top, bottom = points[points[:, 1] <= points[:, 1].min() + 1e-12], points[points[:, 1] >= points[:, 1].max() - 1e-12]
        du = bottom[:, 0].mean() - top[:, 0].mean()
        dv = bottom[:, 1].mean() - top[:, 1].mean()
        result.append(np.degrees(np.arctan2(du, dv)))
    return np.array(result)


@pytest.mark.parametrize("twist", [-40.0, 25.0, 60.0])
def test_sections_twist_as_asked(twist: float) -> None:
    from pipeline.crack.synthesis import LEAN_SETTLE

    template = shaped(roll={"amplitude": 0.0, "twist": twist})
    pattern = template.pattern
    lean = leans(template)
    distance = pattern.distances_from(0)
    meeting = np.flatnonzero(pattern.degrees >= 3)
    to_meeting = np.min(np.abs(pattern.positions[:, None, :] - pattern.positions[meeting][None]).sum(axis=2), axis=1)
    settled = (distance >= LEAN_SETTLE + 1e-9) & (to_meeting >= LEAN_SETTLE + 1e-9)
    # Away from the root and the junction the lean is the twist times the distance from the root.
    assert settled.sum() > 5
    assert np.allclose(lean[settled], np.clip(twist * distance[settled], -60.0, 60.0), atol=1e-6)
    assert lean[0] == 0.0 and np.all(lean[meeting] == 0.0)  # one section where chains meet
    # The blade keeps its depth and its width across (a shear, not a rotation).
    plain = shaped()
    for leaned, straight in zip(template.profiles, plain.profiles):
        a, b = leaned.curves[0], straight.curves[0]
        assert np.array_equal(a.points[:, 1], b.points[:, 1])
        assert a.signed_area() == pytest.approx(b.signed_area(), rel=1e-9)


@pytest.mark.parametrize("across,down", [(300.0, 2.7), (1.0, 0.4), (0.5, 1.0)])
def test_a_scaled_template_keeps_its_leans(across: float, down: float) -> None:
    """A crack's ``width`` and ``depth`` scale its sections' upright shape: the wine glass's blade
    made 300 times wider and 2.7 times deeper keeps its lean (scaled as it stood, a 14-degree lean
    became 88 degrees and the sweep merged the crack into three chains)."""
    template = shaped(roll={"twist": 10.0})
    assert np.allclose(np.degrees(template.section_leans()), leans(template), atol=1e-9)
    scaled = template.with_profiles_scaled(across, down)
    assert np.allclose(leans(scaled), leans(template), atol=1e-9)
    for before, after in zip(template.profiles, scaled.profiles):
        a, b = before.curves[0], after.curves[0]
        assert np.allclose(b.points[:, 1], a.points[:, 1] * down)
        assert b.signed_area() == pytest.approx(a.signed_area() * across * down, rel=1e-9)
    # Upright, the scale is the plain one, to the bit.
    plain = shaped()
    assert not plain.section_leans().any()
    for before, after in zip(plain.profiles, plain.with_profiles_scaled(across, down).profiles):
        assert np.array_equal(after.curves[0].points, before.curves[0].points * [across, down])


def test_the_lean_is_seeded_smooth_and_the_materials() -> None:
    from pipeline.crack.synthesis import MATERIAL_STYLES

    first, again, other = shaped(roll={}), shaped(roll={}), shaped(roll={}, seed=9)
    assert template_to_toml(first) == template_to_toml(again)
    lean = leans(first)
    assert not np.allclose(lean, leans(other))
    assert np.max(np.abs(lean)) <= MATERIAL_STYLES["glass"].roll + 1e-9
    assert np.max(np.abs(lean)) > 0.3 * MATERIAL_STYLES["glass"].roll
    steps = [abs(lean[a.tail] - lean[a.head]) for a in first.pattern.arcs]
    assert max(steps) < 0.5 * MATERIAL_STYLES["glass"].roll  # smooth along the arcs
    assert np.allclose(leans(shaped()), 0.0)  # off unless asked for


@pytest.mark.parametrize("degrees", [-60.0, -14.0, 0.0, 7.5, 33.0, 60.0])
def test_a_leaned_glass_blade_is_a_valid_profile(degrees: float) -> None:
    from pipeline.crack.profile import ProfileCurve
    from pipeline.crack.synthesis import MATERIAL_STYLES

    for material in ("glass", "ice", "stone"):
        profile = MATERIAL_STYLES[material].profile.scaled(0.37).leaned(np.radians(degrees))
        checked = ProfileCurve(profile.points, profile.closed, profile.corners)  # the loader's checks
        assert checked == profile


def test_a_lean_of_ninety_degrees_is_refused() -> None:
    from pipeline.crack.synthesis import MATERIAL_STYLES
    from pipeline.errors import ProfileError

    with pytest.raises(ProfileError, match="lean angle must be finite and within"):
        MATERIAL_STYLES["glass"].profile.leaned(np.pi / 2)
