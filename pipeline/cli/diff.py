"""``crackle diff``: frames against reference frames."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pipeline.cli.options import THRESHOLD_HELP
from pipeline.cli.output import check_writable_folder


def command_diff(arguments: argparse.Namespace) -> int:
    from pipeline.check.diff import Thresholds, diff, report_table

    thresholds = Thresholds().with_overrides(arguments.threshold or [])
    if arguments.output:
        check_writable_folder(Path(arguments.output), "-o")
    if arguments.report:
        check_writable_folder(Path(arguments.report), "--report")
    report = diff(
        Path(arguments.reference),
        Path(arguments.test),
        thresholds,
        Path(arguments.output) if arguments.output else None,
        report_to=Path(arguments.report) if arguments.report else None,
    )
    print(json.dumps(report.as_dict(), allow_nan=False) if arguments.json else report_table(report))
    if arguments.report and not arguments.json:
        print(f"report: {Path(arguments.report) / 'index.html'}")
    return 0 if report.passed else 1


def register(commands: argparse._SubParsersAction) -> None:
    difference = commands.add_parser(
        "diff",
        help="compare frames with reference frames (exit 0 all pass, 1 some differ, 2 bad input)",
        description="Compare two EXR frames, or two folders of frames matched by frame number: the beauty by "
        "LDR-FLIP and relative MSE, albedo/N/depth by absolute error, the crack mask by IoU.",
    )
    difference.add_argument("reference", metavar="REFERENCE", help="reference frame or folder")
    difference.add_argument("test", metavar="TEST", help="frame or folder to check")
    difference.add_argument("--json", action="store_true", help="one JSON object instead of the table")
    difference.add_argument(
        "-o", "--output", metavar="DIR", help="write per-frame FLIP heat maps and reference | test | error pictures (PNG) here"
    )
    difference.add_argument("--report", metavar="DIR", help="write a self-contained HTML report here (DIR/index.html)")
    difference.add_argument("--threshold", action="append", metavar="NAME=VALUE", help=THRESHOLD_HELP)
    difference.set_defaults(run=command_diff)
