"""``crackle atlas list | show | build``: the template atlas."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from pipeline.cli.options import atlas_option
from pipeline.cli.output import atlas_of
from pipeline.errors import CrackleError


def command_atlas_list(arguments: argparse.Namespace) -> int:
    entries = atlas_of(arguments).entries()
    rows = [("material", "name", "nodes", "arcs", "description")]
    rows += [(e.material, e.name, str(e.node_count), str(e.arc_count), e.description) for e in entries]
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    for row in rows:
        print(
            "  ".join(cell.ljust(width) if i < 2 else cell.rjust(width) for i, (cell, width) in enumerate(zip(row[:4], widths)))
            + "  "
            + row[4]
        )
    return 0


def command_atlas_show(arguments: argparse.Namespace) -> int:
    from pipeline.crack.drawing import draw_template

    template = atlas_of(arguments).load(arguments.template)
    output = Path(arguments.output)
    if output.suffix.lower() != ".png":
        raise CrackleError(f"-o {output}: the picture is a PNG; give a file name ending in .png")
    draw_template(template, output)
    print(f"wrote {output} ({template.key}: {template.pattern.node_count} nodes, {template.pattern.arc_count} arcs)")
    return 0


def command_atlas_build(arguments: argparse.Namespace) -> int:
    from pipeline.crack.atlas import build_atlas, read_recipes

    atlas = atlas_of(arguments)
    recipes_path = Path(arguments.recipes) if arguments.recipes else atlas.root / "recipes.toml"
    started = time.perf_counter()
    paths = build_atlas(read_recipes(recipes_path), atlas)
    for path in paths:
        print(f"wrote {path}")
    print(f"built {len(paths)} templates from {recipes_path} in {time.perf_counter() - started:.2f} s")
    return 0


def register(commands: argparse._SubParsersAction) -> None:
    atlas = commands.add_parser(
        "atlas", help="list, draw and build the template atlas", description="The atlas of template crack models, by material."
    )
    atlas_option(atlas)
    atlas_commands = atlas.add_subparsers(dest="atlas_command", metavar="ACTION", required=True)

    listing = atlas_commands.add_parser("list", help="one row per template: material, name, nodes, arcs")
    listing.set_defaults(run=command_atlas_list)

    show = atlas_commands.add_parser("show", help="draw a template's pattern and profile curves to a PNG")
    show.add_argument("template", metavar="MATERIAL/NAME", help="the template to draw, e.g. glass/star")
    show.add_argument("-o", "--output", required=True, metavar="FILE.png", help="the picture to write")
    show.set_defaults(run=command_atlas_show)

    build = atlas_commands.add_parser("build", help="synthesize the atlas from its recipes (atlas/recipes.toml)")
    build.add_argument("--recipes", metavar="FILE", help="recipe file (default: ATLAS/recipes.toml)")
    build.set_defaults(run=command_atlas_build)
