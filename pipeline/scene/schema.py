"""The scene schema, one table per section: every field a scene file may hold, with its type and
meaning. The loader takes its accepted keys from here and scenes/README.md's tables are generated
from here (``python -m pipeline.scene.schema``; a test checks they are current), so the two cannot drift."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Row:
    """One row of a section's table.

    Attributes:
        title: the first column as printed (the field names, or a type of light or environment).
        kind: the type column ("" for tables without one).
        meaning: the last column.
        keys: the keys this row lets a table hold.
        inner: for a field that holds tables of its own (camera keys, a texture, edits), their keys.
    """

    title: str
    kind: str
    meaning: str
    keys: tuple[str, ...]
    inner: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        """The row's first name: the field, or the type of light or environment it is for."""
        return re.findall(r"`(\w+)", self.title)[0]


@dataclass(frozen=True)
class Section:
    """A section of scenes/README.md's schema: its heading, its table's columns and rows."""

    heading: str
    columns: tuple[str, ...]
    rows: tuple[Row, ...]

    def keys(self) -> tuple[str, ...]:
        """Every key the section's table may hold, in the order of its rows."""
        return tuple(key for row in self.rows for key in row.keys)

    def row(self, key: str) -> Row:
        return next(row for row in self.rows if key in row.keys)


SECTIONS: dict[str, Section] = {
    "top": Section(
        "Top level",
        ("field", "type", "meaning"),
        (
            Row("`version`", "int", "the schema version: `1` (required)", ("version",)),
            Row(
                "`name`",
                "string",
                "letters, digits, `-`, `_`; names the output (`renders/<name>/<name>.<frame>.exr`) and the reference set (default: the file's stem)",
                ("name",),
            ),
            Row(
                "`seed`",
                "int",
                "the scene's seed (0): every frame's sampler seed is derived from it and the frame number, so a re-render is identical",
                ("seed",),
            ),
            Row(
                "`render`, `camera`, `environment`, `lights`, `objects`",
                "tables",
                "below; `camera` and at least one of `objects` are required",
                ("render", "camera", "environment", "lights", "objects"),
            ),
        ),
    ),
    "render": Section(
        "`[render]`",
        ("field", "type", "meaning"),
        (
            Row(
                "`resolution`",
                "`[w, h]`",
                "pixels (default 480 x 270), each 1-16384, and at most 2^30 film values (pixels x channels: 5 + 3 albedo + 3 N + 1 depth + 1 crack), what Dr.Jit can allocate: about 9000 x 9000 with every layer",
                ("resolution",),
            ),
            Row(
                "`spp`",
                "int",
                "samples per pixel (32), used exactly. A count the sampler cannot stratify in one pass (`multijitter`: 5, 7, 17, 32, ...; `stratified`: all but squares) is rendered as passes of counts it can, largest first, mixed by their counts: 32 with `multijitter` is 30 + 2, 17 with `stratified` is 16 + 1. The EXR header's `spp` is the count, `sampling` the passes (`multijitter 30 + 2 (32 spp)`)",
                ("spp",),
            ),
            Row(
                "`sampler`",
                "string",
                "`multijitter` (default: stratified and unbiased, the least noise at equal time), `stratified`, `independent`",
                ("sampler",),
            ),
            Row("`max_depth`", "int", "longest light path (16; glass and ice want 16 or more)", ("max_depth",)),
            Row(
                "`denoise`",
                "bool",
                "denoise with Intel Open Image Denoise (default false); `crackle render --denoise/--no-denoise` overrides it",
                ("denoise",),
            ),
            Row("`denoise_quality`", "string", "`high` (default), `balanced`, `fast`", ("denoise_quality",)),
            Row(
                "`frames`",
                "`[first, last]`",
                "inclusive frame range (default `[0, 0]`); frame numbers up to 2^31 - 1 (the EXR header's int32), at most 1,000,000 frames per render",
                ("frames",),
            ),
            Row("`fps`", "number", "frames per second (24)", ("fps",)),
            Row("`variant`", "string", "`auto` (cuda_ad_rgb, else llvm_ad_rgb, else scalar_rgb), or one of those", ("variant",)),
            Row(
                "`aovs`",
                "list",
                "of `albedo`, `N`, `depth`, `crack` (all by default) and `cryptomatte` (ID mattes); see Output",
                ("aovs",),
            ),
            Row(
                "`clamp`",
                "number",
                "largest radiance one sample may carry (0, the default: no clamp). Biased: it darkens caustics a little, and removes the fireflies that glass and small bright lights cause",
                ("clamp",),
            ),
            Row(
                "`lod_pixels`",
                "number",
                'a crack with `lod = "auto"` is drawn as maps in a frame where its widest cross section spans fewer pixels than this (2), as carved geometry where it spans more than 1.5 times this; in between it stays as it was in the frame before, so a camera move does not flicker between the two',
                ("lod_pixels",),
            ),
            Row(
                "`guide_spp`",
                "int",
                "samples per pixel of the auxiliary layers' own pass (albedo, N, depth, crack): 0, the default, takes a quarter of `spp`, at least 4 and at most `spp` (reference sets take all of `spp`); up to `spp` for a crack mask as finely antialiased as the beauty",
                ("guide_spp",),
            ),
            Row(
                "`color_space`",
                "string",
                "the colour space frames are written in: `rec709` (linear Rec.709, D65: what the renderer makes; default) or "
                "`acescg` (ACES AP1, converted by OpenColorIO's built-in ACES 2.0 config); every EXR carries its "
                "`chromaticities` and `colorSpace`",
                ("color_space",),
            ),
        ),
    ),
    "camera": Section(
        "`[camera]`",
        ("field", "type", "meaning"),
        (
            Row("`fov`", "degrees", "horizontal field of view (40)", ("fov",)),
            Row(
                "`keys`",
                "list of `{ time, origin, target, up }`",
                "keyframes, interpolated linearly, held outside their range; a key may also give the lens fields below (`aperture_radius` or `f_number`, `focus_distance` or `focus_point`), which override the camera's for it",
                ("keys",),
                ("time", "origin", "target", "up", "aperture_radius", "f_number", "focus_distance", "focus_point"),
            ),
            Row(
                "`aperture_radius` or `f_number`",
                "number",
                "depth of field (thin lens): the aperture radius in world units, or an f-number converted with the focal length a `sensor_width`-wide sensor (36 mm) needs for `fov` (world units taken as metres). 0 or absent: a pinhole, all sharp",
                ("aperture_radius", "f_number"),
            ),
            Row(
                "`focus_distance` or `focus_point`",
                "number or `[x, y, z]`",
                "the plane in focus: its distance from the camera, or a world point on it (default: the target's distance)",
                ("focus_distance", "focus_point"),
            ),
            Row("`sensor_width`", "mm", "for `f_number` (36)", ("sensor_width",)),
        ),
    ),
    "environment": Section(
        "`[environment]`",
        ("`type`", "fields"),
        (
            Row("`constant` (default)", "", "`radiance`: the light from every direction (0.5)", ("type", "radiance")),
            Row(
                "`envmap`",
                "",
                "`file`: a latitude-longitude HDR image (`.exr` or Radiance `.hdr`), +z up, its centre column facing -y; `rotation`: degrees counter-clockwise about z; `strength`: multiplier (1)",
                ("type", "file", "rotation", "strength"),
            ),
            Row(
                "`sunsky`",
                "",
                "a physical sky with sun: `sun_direction` (towards the sun), `turbidity` 1-10 (3), `sun_scale`, `sky_scale` (1), `albedo` of the ground 0-1 (0.3)",
                ("type", "sun_direction", "turbidity", "sun_scale", "sky_scale", "albedo"),
            ),
        ),
    ),
    "lights": Section(
        "`[[lights]]`",
        ("`type`", "fields"),
        (
            Row("`directional`", "", "`direction` (of travel), `irradiance`", ("type", "direction", "irradiance")),
            Row("`point`", "", "`position`, `intensity`", ("type", "position", "intensity")),
            Row(
                "`spot`",
                "",
                "`position`, `target`, `intensity`, `cutoff_angle` (30: no light beyond), `beam_width` (20: full intensity within)",
                ("type", "position", "target", "intensity", "cutoff_angle", "beam_width"),
            ),
            Row(
                "`rectangle`",
                "",
                "`position`, `target` (it faces it), `size = [w, h]`, `radiance`, `two_sided` (false)",
                ("type", "position", "target", "size", "radiance", "two_sided"),
            ),
            Row(
                "`disk`",
                "",
                "`position`, `target`, `radius`, `radiance`, `two_sided`",
                ("type", "position", "target", "radius", "radiance", "two_sided"),
            ),
            Row("`sphere`", "", "`position`, `radius`, `radiance`", ("type", "position", "radius", "radiance")),
        ),
    ),
    "objects": Section(
        "`[[objects]]`",
        ("field", "type", "meaning"),
        (
            Row("`name`", "string", "unique; the Mitsuba shapes are `<name>_surface` and `<name>_crack`", ("name",)),
            Row(
                "`mesh` or `primitive`",
                "file, or `box`, `pane`, `sphere`, `vase`, `wineglass`, `egg`, `mushroom`",
                "closed triangle mesh; primitives take `size`",
                ("mesh", "primitive"),
            ),
            Row(
                "`size`",
                "list",
                "box/pane `[x, y, z]`, sphere `[radius]`, vase and wineglass `[radius, height, wall]`, egg `[radius, height]`, mushroom `[cap radius, height, stem radius]` (turned solids stand on z = 0)",
                ("size",),
            ),
            Row(
                "`translate`, `rotate`, `scale`",
                "`[x, y, z]`, degrees about X then Y then Z, number",
                "object to world",
                ("translate", "rotate", "scale"),
            ),
            Row("`smooth`", "bool", "smooth shading normals on the surface (true); crack walls are always flat", ("smooth",)),
            Row("`crease_angle`", "degrees", "edges turning more than this stay hard (40)", ("crease_angle",)),
            Row(
                "`repair`",
                "bool",
                "a mesh file only: close an open mesh before cracking it, as `crackle carve --repair` does (rim points on one spot joined, the other holes capped with flat fans); false by default, and an open mesh is then an error that says so",
                ("repair",),
            ),
            Row(
                "`cracks`", "list of `[[objects.cracks]]` tables", "the object's cracks (none by default); see below", ("cracks",)
            ),
            Row(
                "`pieces`",
                "`{ remove, keep, min_share, small }`",
                'a crack that goes through the object splits it into pieces (its connected components; ids by volume, 0 the largest once every crack has grown, and a piece keeps its id as the crack grows until it splits, the part holding its largest final piece keeping it; `crackle carve SCENE --object NAME --pieces DIR` lists them): `remove` leaves the pieces a selector names out of the frame, `keep` only those; a selector is a list of ids or `{ ids, smallest, largest, containing = [[x, y, z], ...], within = { center, radius } }` (world; the union); a component below `min_share` of the object\'s volume (0.001) is dust: `small = "merge"` (default: it stays, part of the piece nearest it) or `"drop"`',
                ("pieces",),
                ("remove", "keep", "min_share", "small"),
            ),
            Row(
                "`break`",
                "`{ time, pieces, impulse = { point, strength }, gravity, substeps }`",
                "from `time` (seconds) the chosen pieces (a selector, or `\"all\"`; default every piece but the largest, which stays put) fall as rigid bodies (MuJoCo, colliding by convex hulls with each other and the scene's other objects) and come to rest; before it the cracks grow as without it. `impulse` throws pieces away from `point` (world) at `strength` m/s there, falling off over a quarter of the object's size; `gravity` (`[0, 0, -9.81]`), `substeps` per frame (64: a step of 0.65 ms at 24 fps, so a shard landing at 1.5 m/s sinks under 1 mm). The simulation is a cached stage",
                ("break",),
                ("time", "pieces", "impulse", "gravity", "substeps"),
            ),
            Row(
                "`material`, `crack_material`",
                "name or table",
                "see Materials; `crack_material` defaults to `material` (give it its own colour for dirt in stone cracks, frosted for glass fracture faces)",
                ("material", "crack_material"),
            ),
        ),
    ),
    "material": Section(
        "Materials",
        ("field", "meaning"),
        (
            Row(
                "`type`",
                "",
                'the kind (below); a material given by its name alone, `material = "ice"`, is `{ type = "ice" }`',
                ("type",),
            ),
            Row("`color`", "", "base colour in 0..1 (diffuse reflectance; a metal's tint)", ("color",)),
            Row("`roughness`", "", "microfacet roughness in (0, 1]; on glass or ice it makes frosted glass", ("roughness",)),
            Row("`frosted`", "", "glass or ice only: rough, with roughness 0.15 unless given", ("frosted",)),
            Row("`ior`", "", "refractive index (glass, ice, marble, plastic)", ("ior",)),
            Row(
                "`tint`, `tint_distance`",
                "",
                "glass or ice only: absorption inside the solid; light that travels `tint_distance` world units through it takes the colour `tint` (so a thin crack wall stays clear and a thick slab turns blue). Rendered with Mitsuba's `volpath`",
                ("tint", "tint_distance"),
            ),
            Row(
                "`scatter`",
                "",
                "glass or ice only: light inside scatters once every `scatter` world units on average (bubbles and flaws: a homogeneous medium, forward scattering with Henyey-Greenstein g = 0.6), so depth reads as depth in ice; absent: none. Rendered with Mitsuba's `volpath`; it costs samples (see docs/lookdev)",
                ("scatter",),
            ),
            Row(
                "`two_sided`",
                "",
                "opaque materials only: reflect on both sides of every face (false); crack walls inside a clear solid, e.g. the white fracture planes of crushed ice seen through it. Glass and ice let light through both sides already",
                ("two_sided",),
            ),
            Row(
                "`texture`",
                "",
                '`"marble"`, `"wood"`, `"chessboard"` (8 x 8 marble squares per repeat), an image file, or `{ type = "marble" or "wood" or "chessboard" or "file", file, scale, seed, resolution }`: the colour comes from the texture (procedural ones are baked from `color` with `seed` at `resolution` pixels, 512, and tile); texture coordinates are box-projected in object space, one repeat per `scale` world units (1)',
                ("texture",),
                ("type", "file", "scale", "seed", "resolution"),
            ),
            Row(
                "`relief`",
                "",
                "crack walls only (an object's surface never carries it): fine relief, a procedural normal map of wavy ridges (Wallner lines, hackle) and noise that breaks the walls' reflections up; `true` (glass and ice: the default, strength 0.3 and 0.45), `false` (flat walls; the default for the other kinds), or `{ scale, strength, seed, resolution }`: one repeat (six ridges) per `scale` world units (0.1) in the walls' box-projected coordinates (a textured crack material's repeat is its texture's `scale`), `strength` in (0, 1] (the steepest normals lean `atan(2 strength)`), baked at `resolution` pixels (256)",
                ("relief",),
                ("scale", "strength", "seed", "resolution"),
            ),
        ),
    ),
    "crack": Section(
        "`[[objects.cracks]]`",
        ("field", "type", "meaning"),
        (
            Row("`template` or `template_file`", '`"material/name"` or a template file', "", ("template", "template_file")),
            Row(
                "`at` or `ray`",
                "`[x, y, z]` on the surface, or `[ox, oy, oz, dx, dy, dz]`",
                "the anchor (impact point)",
                ("at", "ray"),
            ),
            Row("`toward`", "`[x, y, z]`", "the pattern's reference direction, projected onto the surface", ("toward",)),
            Row(
                "`scale`",
                "number",
                "world units per pattern unit (default a quarter of the object's size); a crack that would reach more than 8 object sizes along its arcs is an error (it would wrap the object many times, and mapping it has no useful end)",
                ("scale",),
            ),
            Row("`depth`", "number", "make the deepest cross section this deep (world units)", ("depth",)),
            Row(
                "`width`",
                "number",
                "make the widest cross section this wide (world units): widen a crack that is thinner than a pixel at the picture's size, without a new template; the rest of each profile keeps its shape and taper",
                ("width",),
            ),
            Row("`seed`", "int", "re-synthesize the template from its recipe with this seed", ("seed",)),
            Row(
                "`start_time`",
                "seconds",
                "when the crack starts (0 when not given; negative: already partly or fully grown at frame 0)",
                ("start_time",),
            ),
            Row(
                "`duration`",
                "seconds",
                "the crack reaches its farthest node `duration` seconds after `start_time`; the speed follows from its arcs' lengths on the surface (their pattern lengths times `scale`). The default, when neither `duration` nor `speed` is given, is 1 s. Each cross section then takes `growth_time` to open, so the crack is complete `growth_time` after it reaches its farthest node",
                ("duration",),
            ),
            Row(
                "`speed`",
                "world units/s",
                "the other way to time it: the propagation speed along the surface (give `speed` or `duration`, not both)",
                ("speed",),
            ),
            Row(
                "`growth_time`",
                "seconds",
                "how long one cross section takes to open, from a hairline to its full size (0.25)",
                ("growth_time",),
            ),
            Row("`carrier`", "bool", "map onto a smooth carrier surface (bumpy meshes)", ("carrier",)),
            Row(
                "`impact`",
                "bool or `{ crushed, crater }`",
                "the crushed zone where the crack was struck (its root node): crack walls frosted within `crushed` and a chipped crater of radius `crater`, both in shares of the crack's `scale`; `true` (the default) gives the template material's (glass 0.08 and 0.025, ice 0.14 and 0.05; none for stone, clay, wood and metal), `false` none; the crater stays shallower than the crack, 0.3 of its radius and 0.3 of the object's thickness there, and both open with the root's cross section; only glass and ice crack materials frost",
                ("impact",),
                ("crushed", "crater"),
            ),
            Row(
                "`lod`",
                "string",
                "how the crack is drawn (the paper's closing suggestion): `geometry` (the default: carved), `maps` (a bump map of its cross sections' depth and a mask that blends in the crack material, baked over a UV atlas of the uncarved surface: far cheaper, right where the crack is a few pixels wide) or `auto` (by its width on screen, per frame; see `render.lod_pixels`)",
                ("lod",),
            ),
            Row(
                "`edits`",
                "list of `{ node, delay, growth_scale }`",
                "delay (or advance) a subtree, slow down (or speed up) its growth",
                ("edits",),
                ("node", "delay", "growth_scale"),
            ),
        ),
    ),
}


def markdown(section: Section) -> str:
    """A section's table as scenes/README.md prints it."""
    lines = ["| " + " | ".join(section.columns) + " |", "| " + " | ".join("---" for _ in section.columns) + " |"]
    for row in section.rows:
        cells = (row.title, row.kind, row.meaning) if len(section.columns) == 3 else (row.title, row.meaning)
        lines.append(("| " + " | ".join(cells) + " |").replace("|  |", "| |"))
    return "\n".join(lines)


def with_tables(readme: str) -> str:
    """``readme`` with every table between ``<!-- schema: NAME -->`` and ``<!-- end schema -->``
    written from :data:`SECTIONS`."""

    def table(match: re.Match) -> str:
        return f"<!-- schema: {match.group(1)} -->\n{markdown(SECTIONS[match.group(1)])}\n<!-- end schema -->"

    return re.sub(r"<!-- schema: (\w+) -->\n.*?\n<!-- end schema -->", table, readme, flags=re.S)


if __name__ == "__main__":
    # Rewrite the tables of scenes/README.md in place (python -m pipeline.scene.schema).
    path = Path(__file__).resolve().parents[2] / "scenes" / "README.md"
    path.write_text(with_tables(path.read_text()))
