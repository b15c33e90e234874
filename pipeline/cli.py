"""The ``crackle`` command line.

Every :class:`~pipeline.errors.CrackleError` ends as ``crackle: error: ...`` on stderr and
exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from pipeline import __version__
from pipeline.errors import CrackleError


def _atlas(arguments: argparse.Namespace):  # -> Atlas; imported lazily to keep --help fast
    from pipeline.atlas import Atlas

    return Atlas(Path(arguments.atlas)) if arguments.atlas else Atlas.default()


def command_atlas_list(arguments: argparse.Namespace) -> int:
    entries = _atlas(arguments).entries()
    rows = [("material", "name", "nodes", "arcs", "description")]
    rows += [(e.material, e.name, str(e.node_count), str(e.arc_count), e.description) for e in entries]
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    for row in rows:
        print("  ".join(cell.ljust(width) if i < 2 else cell.rjust(width) for i, (cell, width) in enumerate(zip(row[:4], widths)))
              + "  " + row[4])
    return 0


def command_atlas_show(arguments: argparse.Namespace) -> int:
    from pipeline.preview import draw_template

    template = _atlas(arguments).load(arguments.template)
    output = Path(arguments.output)
    if output.suffix.lower() != ".png":
        raise CrackleError(f"-o {output}: the picture is a PNG; give a file name ending in .png")
    draw_template(template, output)
    print(f"wrote {output} ({template.key}: {template.pattern.node_count} nodes, {template.pattern.arc_count} arcs)")
    return 0


def command_atlas_build(arguments: argparse.Namespace) -> int:
    from pipeline.atlas import build_atlas, read_recipes

    atlas = _atlas(arguments)
    recipes_path = Path(arguments.recipes) if arguments.recipes else atlas.root / "recipes.toml"
    started = time.perf_counter()
    paths = build_atlas(read_recipes(recipes_path), atlas)
    for path in paths:
        print(f"wrote {path}")
    print(f"built {len(paths)} templates from {recipes_path} in {time.perf_counter() - started:.2f} s")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="crackle",
        description="Grow cracks and fractures on 3D objects (Desbenoit, Galin, Akkouche 2005) and render them.",
    )
    parser.add_argument("--version", action="version", version=f"crackle {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    atlas = commands.add_parser("atlas", help="list, draw and build the template atlas",
                                description="The atlas of template crack models, by material.")
    atlas.add_argument("--atlas", metavar="DIR", help="atlas folder (default: $CRACKLE_ATLAS or the repository's atlas/)")
    atlas_commands = atlas.add_subparsers(dest="atlas_command", metavar="ACTION", required=True)

    listing = atlas_commands.add_parser("list", help="one row per template: material, name, nodes, arcs")
    listing.set_defaults(run=command_atlas_list)

    show = atlas_commands.add_parser("show", help="draw a template's pattern and profile curves to a PNG")
    show.add_argument("template", metavar="MATERIAL/NAME")
    show.add_argument("-o", "--output", required=True, metavar="FILE.png")
    show.set_defaults(run=command_atlas_show)

    build = atlas_commands.add_parser("build", help="synthesize the atlas from its recipes (atlas/recipes.toml)")
    build.add_argument("--recipes", metavar="FILE", help="recipe file (default: ATLAS/recipes.toml)")
    build.set_defaults(run=command_atlas_build)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    arguments = parser.parse_args(argv)
    try:
        return arguments.run(arguments)
    except CrackleError as error:
        for line in error.problems:
            print(f"crackle: error: {line}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("crackle: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
