"""``crackle reference bless | check``: reference sets of frames."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from pipeline.cli.options import THRESHOLD_HELP, atlas_option, cache_options, frame_range, render_options, variant_option
from pipeline.cli.output import atlas_of, check_writable_folder, stage_cache
from pipeline.errors import CrackleError


def _reference_scene(arguments: argparse.Namespace):  # -> (scene, folder, variant)
    from pipeline.check.reference import default_reference_folder
    from pipeline.render.variants import choose_variant
    from pipeline.stages.graph import checked_scene

    scene = checked_scene(Path(arguments.scene), atlas_of(arguments), stage_cache(arguments))
    folder = Path(arguments.reference) if arguments.reference else default_reference_folder(scene)
    return scene, folder, choose_variant(arguments.variant or scene.render.variant)


def command_reference_bless(arguments: argparse.Namespace) -> int:
    from pipeline.check.reference import PROVENANCE, ReferenceSettings, bless, read_provenance, settings_of
    from pipeline.render.variants import choose_variant

    scene, folder, _ = _reference_scene(arguments)
    if folder.exists() and not folder.is_dir():
        raise CrackleError(f"--reference {folder}: exists and is not a folder")
    check_writable_folder(folder, "--reference")
    given = ReferenceSettings(
        arguments.frames or (), arguments.resolution, arguments.spp, arguments.denoise, arguments.variant, arguments.seed
    )
    existing = (folder / PROVENANCE).is_file()
    if existing:
        given = given.or_else(settings_of(read_provenance(scene, folder)))  # what is not given stays the set's own
    settings = given.or_else(ReferenceSettings(scene.render.frames))
    variant = choose_variant(settings.variant or scene.render.variant)
    provenance = bless(scene, folder, settings, variant, atlas_of(arguments), stage_cache(arguments))
    frames = settings.frames
    if int(provenance["recorded"]["spp"] or 0) < 16:
        print(
            f"crackle: warning: {provenance['recorded']['spp']} spp: each pixel's noise is then estimated from "
            "so few samples that checks against this set miss real changes; bless with --spp 16 or more",
            file=sys.stderr,
        )
    recorded = provenance["settings"]
    kept = " (the set's own settings where none were given)" if existing else ""
    print(
        f"blessed {frames[1] - frames[0] + 1} frame(s) of {scene.name} in {folder}/ at {recorded['resolution'][0]}x"
        f"{recorded['resolution'][1]}, {recorded['spp']} spp, {provenance['recorded']['variant']}, seed "
        f"{recorded['seed']}{kept}; provenance in {folder}/provenance.json"
    )
    return 0


def command_reference_check(arguments: argparse.Namespace) -> int:
    from pipeline.check.diff import Thresholds, report_table
    from pipeline.check.reference import bless_command, check_set, settings_of

    scene, folder, variant = _reference_scene(arguments)
    if arguments.seed is not None:  # the same picture with other noise: what the thresholds must pass
        scene = dataclasses.replace(scene, seed=arguments.seed)
    thresholds = Thresholds().with_overrides(arguments.threshold or [])
    for option, value in (("-o", arguments.output), ("--report", arguments.report)):
        if value:
            check_writable_folder(Path(value), option)
    report, provenance = check_set(
        scene,
        folder,
        variant,
        atlas_of(arguments),
        stage_cache(arguments),
        thresholds,
        Path(arguments.output) if arguments.output else None,
        report_to=Path(arguments.report) if arguments.report else None,
        frames=arguments.frames,
    )
    print(json.dumps(report.as_dict(), allow_nan=False) if arguments.json else report_table(report))
    if arguments.report and not arguments.json:
        print(f"report: {Path(arguments.report) / 'index.html'}")
    if not report.passed:
        print(
            f"crackle: {scene.name} differs from its reference in {folder}/ (blessed {provenance['date']} with "
            f"{provenance['recorded']['variant']}); if the change is intended, bless it again: "
            f"{bless_command(scene, folder, settings_of(provenance))}",
            file=sys.stderr,
        )
    return 0 if report.passed else 1


def register(commands: argparse._SubParsersAction) -> None:
    reference = commands.add_parser(
        "reference",
        help="reference sets: bless frames as right, check renders against them",
        description="A reference set is a folder of frames and their provenance.json.",
    )
    reference_commands = reference.add_subparsers(dest="reference_command", metavar="ACTION", required=True)
    bless_parser = reference_commands.add_parser(
        "bless",
        help="render a scene's frames into its reference set",
        description="Render frames into a new reference set and swap it in whole. Into an existing set, every "
        "setting not given (frames, resolution, spp, variant, seed, denoise) is the set's own.",
    )
    check_parser = reference_commands.add_parser(
        "check",
        help="render the reference's frames at its settings and compare "
        "(exit 0 all pass, 1 some differ, 2 bad input or no reference)",
    )
    for action in (bless_parser, check_parser):
        action.add_argument("scene", metavar="SCENE", help="the scene file (.toml)")
        action.add_argument("--reference", metavar="DIR", help="the set's folder (default: <scene folder>/references/<name>/)")
        variant_option(action)
        atlas_option(action)
        cache_options(action)
    render_options(bless_parser, "frames to bless (default: the set's, else the scene's)")
    bless_parser.add_argument(
        "--seed", type=int, metavar="N", help="the scene seed to render with (default: the set's, else the scene's)"
    )
    bless_parser.add_argument(
        "--denoise",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="denoise the frames (default: the set's, else the scene's render.denoise)",
    )
    bless_parser.set_defaults(run=command_reference_bless)
    check_parser.add_argument("--json", action="store_true", help="one JSON object instead of the table")
    check_parser.add_argument("-o", "--output", metavar="DIR", help="heat maps and reference | test | error pictures")
    check_parser.add_argument("--threshold", action="append", metavar="NAME=VALUE", help=THRESHOLD_HELP)
    check_parser.add_argument("--report", metavar="DIR", help="write a self-contained HTML report here (DIR/index.html)")
    check_parser.add_argument("--frames", type=frame_range, metavar="A-B", help="check only these of the set's frames")
    check_parser.add_argument(
        "--seed",
        type=int,
        metavar="N",
        help="render with this scene seed instead: the same picture with other noise, which must pass (a test of the thresholds)",
    )
    check_parser.set_defaults(run=command_reference_check)
