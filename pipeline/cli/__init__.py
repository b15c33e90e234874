"""The ``crackle`` command line: one module per command (its parser and its run), the option
groups they share in :mod:`pipeline.cli.options`, what they print in :mod:`pipeline.cli.output`.

Every :class:`~pipeline.errors.CrackleError` ends as ``crackle: error: ...`` on stderr and
exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from pipeline import __version__
from pipeline.cli import atlas, cache, carve, diff, edit, export, grow, preview, reference, render, wedge
from pipeline.cli.options import join_negative_vectors
from pipeline.cli.output import Progress
from pipeline.errors import CrackleError

__all__ = ["Progress", "build_parser", "main"]

#: The commands in the order ``crackle --help`` lists them.
COMMANDS = (atlas, carve, grow, render, export, edit, diff, reference, preview, wedge, cache)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="crackle", description="Grow cracks and fractures on 3D objects (Desbenoit, Galin, Akkouche 2005) and render them."
    )
    parser.add_argument("--version", action="version", version=f"crackle {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in COMMANDS:
        command.register(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    arguments = parser.parse_args(join_negative_vectors(sys.argv[1:] if argv is None else argv))
    try:
        return arguments.run(arguments)
    except CrackleError as error:
        for line in error.problems:
            print(f"crackle: error: {line}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("crackle: interrupted", file=sys.stderr)
        return 130
