"""``crackle cache info | prune | clear``: the stage cache."""

from __future__ import annotations

import argparse
import json
import sys

from pipeline.cli.options import cache_options
from pipeline.cli.output import size_text, stage_cache


def command_cache_info(arguments: argparse.Namespace) -> int:
    info = stage_cache(arguments).info()
    if arguments.json:
        print(json.dumps(info))
        return 0
    print(f"cache: {info['root']} ({size_text(info['bytes'])})")
    for stage, row in sorted(info["stages"].items()):
        print(f"  {stage:<16} {row['entries']:>7} entries  {size_text(row['bytes']):>10}")
    last = info["last_run"]
    if last:
        print(f"last run: crackle {last.get('command')} at {last.get('finished')}")
        for stage, numbers in sorted(last.get("stages", {}).items()):
            print(
                f"  {stage:<16} {numbers.get('hits', 0):>7} hits  {numbers.get('misses', 0):>7} misses  "
                f"{numbers.get('seconds', 0.0):9.2f} s computing"
            )
    return 0


def _removal_report(what: str, removal) -> int:  # removal: pipeline.stages.cache.Removal
    print(what)
    if removal.failed:
        print(
            f"crackle: error: could not remove {removal.failed} entries ({size_text(removal.failed_bytes)}): "
            f"{removal.reason}; is the cache read-only?",
            file=sys.stderr,
        )
        return 1
    return 0


def command_cache_prune(arguments: argparse.Namespace) -> int:
    from pipeline.stages.cache import parse_size

    limit = parse_size(arguments.max_size)
    cache = stage_cache(arguments)
    removal = cache.prune(limit)
    return _removal_report(
        f"removed {removal.removed} entries ({size_text(removal.removed_bytes)}) from {cache.root}, least "
        f"recently used first; the cache now holds {size_text(sum(e[2] for e in cache.entries()))} "
        f"(limit {size_text(limit)})",
        removal,
    )


def command_cache_clear(arguments: argparse.Namespace) -> int:
    cache = stage_cache(arguments)
    removal = cache.clear()
    return _removal_report(
        f"cleared {cache.root}: removed {removal.removed} entries ({size_text(removal.removed_bytes)})", removal
    )


def register(commands: argparse._SubParsersAction) -> None:
    cache = commands.add_parser(
        "cache",
        help="the stage cache: info, prune, clear",
        description="Every stage's results are cached on disk by content key.",
    )
    cache_commands = cache.add_subparsers(dest="cache_command", metavar="ACTION", required=True)
    info = cache_commands.add_parser("info", help="entries and bytes per stage, hits and misses of the last run")
    info.add_argument("--json", action="store_true", help="one JSON object instead of the table")
    info.set_defaults(run=command_cache_info)
    prune = cache_commands.add_parser("prune", help="remove least recently used entries down to a size")
    prune.add_argument("--max-size", required=True, metavar="SIZE", help="e.g. 500M, 2G")
    prune.set_defaults(run=command_cache_prune)
    clear = cache_commands.add_parser("clear", help="remove every entry")
    clear.set_defaults(run=command_cache_clear)
    for action in (info, prune, clear):
        cache_options(action, can_turn_off=False)
