"""The one registry of material kinds: names, what they are made of, and their physical defaults.

"Material" means one thing in crackle: a kind of matter (glass, ice, stone, ...). The atlas files
its templates under the kinds that crack in characteristic ways (``atlas=True``); a scene gives
each object a material of any kind, with these defaults filled in by the scene loader, so a
renderer backend never invents a number. Colours are linear RGB reflectances in [0, 1].

Families tell a backend which reflectance model to use:

* ``dielectric``: a clear solid with a refractive index (smooth, or rough when ``roughness`` is set
  or the material is frosted); optionally absorbing inside (tinted glass, blue ice);
* ``diffuse``: a matte surface;
* ``plastic``: a diffuse base under a glossy coat (polished stone such as marble);
* ``conductor``: a metal (its ``conductor`` names the measured metal).
"""

from __future__ import annotations

from dataclasses import dataclass

FAMILIES = ("dielectric", "diffuse", "plastic", "conductor")


@dataclass(frozen=True)
class MaterialKind:
    """One kind of material.

    Attributes:
        name: the name scenes and the atlas use.
        family: one of :data:`FAMILIES`.
        color: default base colour (diffuse reflectance; a metal's specular tint), linear RGB.
        ior: default refractive index (dielectrics and plastics), else None.
        roughness: default microfacet roughness (GGX alpha), None for smooth or matte.
        frosted_roughness: roughness a dielectric gets when it is ``frosted`` without one given.
        conductor: the measured metal of a conductor (Mitsuba's names, e.g. ``Al``), else None.
        texture: default procedural texture (see :mod:`pipeline.scene.textures`), else None.
        atlas: the atlas has templates of this material.
        relief: default strength of the relief on crack walls of this material (0: flat walls
            unless a scene asks; glass and ice fracture faces carry Wallner lines and hackle).
        impact: for templates of this atlas material, the default crushed zone at the impact
            node: ``(crushed, crater)`` radii as shares of the crack's scale (its pattern units);
            ``(0, 0)``: none (stone, clay and wood open without being struck).
        crushed_roughness: roughness of the crushed walls there (a dielectric crack material).
    """

    name: str
    family: str
    color: tuple[float, float, float]
    ior: float | None = None
    roughness: float | None = None
    frosted_roughness: float = 0.15
    conductor: str | None = None
    texture: str | None = None
    atlas: bool = False
    relief: float = 0.0
    impact: tuple[float, float] = (0.0, 0.0)
    crushed_roughness: float = 0.5


#: Every material kind, in the order the atlas lists its materials first.
KINDS: dict[str, MaterialKind] = {
    kind.name: kind
    for kind in (
        MaterialKind("glass", "dielectric", (1.0, 1.0, 1.0), ior=1.5, atlas=True, relief=0.3, impact=(0.08, 0.025)),
        MaterialKind(
            "ice", "dielectric", (1.0, 1.0, 1.0), ior=1.31, atlas=True, relief=0.45, impact=(0.14, 0.05), crushed_roughness=0.6
        ),
        MaterialKind("stone", "diffuse", (0.55, 0.53, 0.5), atlas=True),
        MaterialKind("wood", "diffuse", (0.5, 0.33, 0.18), atlas=True),
        MaterialKind("clay", "diffuse", (0.62, 0.38, 0.26), atlas=True),
        MaterialKind("metal", "conductor", (0.9, 0.9, 0.9), roughness=0.2, conductor="Al", atlas=True),
        MaterialKind("marble", "plastic", (0.85, 0.84, 0.82), ior=1.49, roughness=0.08, texture="marble"),
        MaterialKind("diffuse", "diffuse", (0.7, 0.7, 0.7)),
        MaterialKind("plastic", "plastic", (0.6, 0.6, 0.6), ior=1.49, roughness=0.3),
    )
}

#: The materials the atlas files templates under, in atlas order.
ATLAS_MATERIALS: tuple[str, ...] = tuple(name for name, kind in KINDS.items() if kind.atlas)


def kind_names(materials) -> dict:
    """A name for each distinct key of ``materials`` (``(key, kind)`` pairs, in order): the first
    of a kind is named by the kind (``glass``), the next ones by the kind and a number
    (``glass_2``), as Cryptomatte's material mattes and an export's materials are named."""
    names: dict = {}
    taken: dict[str, int] = {}
    for key, kind in materials:
        if key not in names:
            taken[kind] = taken.get(kind, 0) + 1
            names[key] = kind if taken[kind] == 1 else f"{kind}_{taken[kind]}"
    return names
