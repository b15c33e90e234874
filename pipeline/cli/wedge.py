"""``crackle wedge``: a scene once per combination of field values, with a contact sheet."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pipeline.cli.options import atlas_option, cache_options, quiet_option, render_options, variant_option
from pipeline.cli.output import atlas_of, check_writable_folder, progress_for, stage_cache
from pipeline.errors import CrackleError


def command_wedge(arguments: argparse.Namespace) -> int:
    from pipeline.render.variants import choose_variant
    from pipeline.scene.wedge import parse_set, variations
    from pipeline.stages.graph import checked_scene
    from pipeline.stages.wedge import render_wedge, validate_variations

    fields = [parse_set(text) for text in arguments.set or []] + [parse_set(text, "--link") for text in arguments.link or []]
    atlas = atlas_of(arguments)
    cache = stage_cache(arguments)
    checked_scene(Path(arguments.scene), atlas, cache)  # the file itself first, its problems as every command words them
    made = variations(Path(arguments.scene), fields, atlas)
    scene = made[0].scene
    out_dir = Path(arguments.out) if arguments.out else Path("renders") / f"{scene.name}-wedge"
    if out_dir.exists() and not out_dir.is_dir():
        raise CrackleError(f"--out {out_dir}: exists and is not a folder")
    check_writable_folder(out_dir, "--out")
    validate_variations(made, atlas, cache)  # every variation's geometry before anything renders
    frames = arguments.frames or (scene.render.frames[1], scene.render.frames[1])  # the last: the crack grown
    variant = choose_variant(arguments.variant or scene.render.variant)
    from pipeline.stages.request import RenderRequest

    request = RenderRequest(frames, out_dir, variant, arguments.resolution, arguments.spp, force=arguments.force)
    summary = render_wedge(made, request, atlas, cache, progress_for(arguments))
    cache.record_run("wedge", summary["cache"])
    if arguments.json:
        print(json.dumps(summary))
    else:
        stages = ", ".join(
            f"{name} {numbers.get('hits', 0)} hit(s) / {numbers.get('misses', 0)} computed"
            for name, numbers in summary["cache"].items()
            if isinstance(numbers, dict)
        )
        rendered = sum(v["rendered"] for v in summary["variations"])
        skipped = sum(v["skipped"] for v in summary["variations"])
        frames_said = (
            f"every one of the {skipped} frame(s) was up to date and skipped (--force renders them again)"
            if not rendered
            else f"{rendered} frame(s) rendered, {skipped} up to date and skipped"
        )
        print(
            f"wrote {len(made)} variation(s) of {scene.name} to {out_dir}/ (one folder each) and the contact sheet "
            f"{summary['sheet']} in {summary['seconds']:.1f} s; {frames_said}; cache: {stages}"
        )
    return 0


def register(commands: argparse._SubParsersAction) -> None:
    wedge = commands.add_parser(
        "wedge",
        help="render a scene once per combination of field values, with a contact sheet",
        description="Look development: --set FIELD=V1,V2,... (repeatable; dotted scene paths, "
        "e.g. objects.vase.material.ior=1.4,1.5,1.6 or objects.vase.cracks.0.seed=1,2,3) "
        "and --link FIELD,FIELD=V1,V2,... (fields varied together) render every "
        "combination into its own folder and write DIR/wedge.png.",
    )
    wedge.add_argument("scene", metavar="SCENE", help="the scene file (.toml)")
    wedge.add_argument(
        "--set",
        action="append",
        metavar="FIELD=V1,V2,...",
        help="a field and its values (repeatable: every combination is rendered)",
    )
    wedge.add_argument(
        "--link",
        action="append",
        metavar="FIELD,FIELD=V1,V2,...",
        help="fields that take each value together (e.g. a material's ior and its crack material's); "
        "repeatable, combined with every --set",
    )
    render_options(wedge, "frames to render (default: the scene's last, where its cracks have grown)")
    wedge.add_argument("--out", metavar="DIR", help="output folder (default: renders/<scene>-wedge/)")
    variant_option(wedge)
    atlas_option(wedge)
    cache_options(wedge)
    wedge.add_argument("--force", action="store_true", help="re-render frames that are already up to date")
    wedge.add_argument("--json", action="store_true", help="one JSON line instead of the summary")
    quiet_option(wedge)
    wedge.set_defaults(run=command_wedge)
