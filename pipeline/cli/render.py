"""``crackle render``, ``validate`` and ``environment``: scenes to EXR sequences."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pipeline.cli.options import atlas_option, cache_options, positive_int, quiet_option, render_options, variant_option, wxh
from pipeline.cli.output import atlas_of, check_writable_folder, print_schedule, progress_for, stage_cache
from pipeline.errors import CrackleError


def command_validate(arguments: argparse.Namespace) -> int:
    from pipeline.stages.graph import SceneGraph, checked_scene

    problems: list[str] = []
    cache = stage_cache(arguments)
    for path in arguments.scenes:
        try:
            # The geometry checks (meshes, anchors, spans) are the render's own preparation: what
            # validates renders. Through the cache, so a render right after starts with it done.
            scene = checked_scene(Path(path), atlas_of(arguments), cache, geometry=True)
            print(f"{path}: ok ({len(scene.objects)} objects, frames {scene.render.frames[0]}-{scene.render.frames[1]})")
            print_schedule(SceneGraph(scene, atlas_of(arguments), cache), sys.stdout)
        except CrackleError as error:
            problems.extend(error.problems)
    cache.record_run("validate")
    if problems:
        raise CrackleError(problems)
    return 0


def command_render(arguments: argparse.Namespace) -> int:
    from pipeline.render.variants import choose_variant
    from pipeline.scene.model import SceneError
    from pipeline.stages.graph import checked_scene
    from pipeline.stages.sequence import render_sequence

    cache = stage_cache(arguments)
    scene = checked_scene(Path(arguments.scene), atlas_of(arguments), cache)
    frames = arguments.frames or scene.render.frames
    out_dir = Path(arguments.out) if arguments.out else Path("renders") / scene.name
    if out_dir.exists() and not out_dir.is_dir():
        raise CrackleError(f"--out {out_dir}: exists and is not a folder")
    if arguments.resolution:
        from pipeline.scene.loader import film_problem

        problem = film_problem(*arguments.resolution, list(scene.render.aovs))
        if problem:
            raise CrackleError(f"--resolution: {problem}")
    check_writable_folder(out_dir, "--out")
    from pipeline.stages.graph import SceneGraph

    schedule = SceneGraph(scene, atlas_of(arguments), cache)
    try:
        print_schedule(schedule, sys.stderr, arguments.quiet)
    except CrackleError as error:  # a geometry problem: every one of them, as validate reports them
        raise schedule.every_problem(error) if isinstance(error, SceneError) else error from None
    variant = choose_variant(arguments.variant or scene.render.variant)
    from pipeline.stages.request import RenderRequest
    from pipeline.stages.sequence import SequenceWriteError

    request = RenderRequest(
        frames, out_dir, variant, arguments.resolution, arguments.spp, arguments.denoise, force=arguments.force, keep_going=True
    )
    try:
        if arguments.workers or arguments.scheduler:
            from pipeline.stages.farm import Farm, render_on_cluster

            summary = render_on_cluster(
                Path(arguments.scene),
                request,
                cache.root,
                atlas_of(arguments).root,
                Farm(arguments.workers, arguments.scheduler),
                progress_for(arguments),
            )
        else:
            summary = render_sequence(scene, request, atlas_of(arguments), cache, progress_for(arguments))
    except SequenceWriteError as error:  # what was written before the write that failed, then the error
        print(json.dumps(error.summary.as_json()) if arguments.json else error.summary.line())
        raise CrackleError(error.problems) from None
    cache.record_run("render", summary.cache)
    for notice in summary.notices:
        print(f"crackle: {notice}", file=sys.stderr)
    if arguments.json:
        print(json.dumps(summary.as_json()))
    else:
        print(summary.line())
    for frame, message in summary.failed:
        print(f"crackle: error: frame {frame} failed: {message}", file=sys.stderr)
    return 1 if summary.failed else 0


def command_environment(arguments: argparse.Namespace) -> int:
    from pipeline.render.exr import write_image
    from pipeline.scene.procedural import studio_environment

    output = Path(arguments.output)
    if output.suffix.lower() != ".exr":
        raise CrackleError(f"-o {output}: an environment map is written as EXR; give a file name ending in .exr")
    width, height = arguments.resolution
    write_image(output, studio_environment(width, height))
    print(f"wrote {output} (studio environment, {width} x {height}, latitude-longitude, +z up)")
    return 0


def register(commands: argparse._SubParsersAction) -> None:
    render = commands.add_parser("render", help="render a scene to an EXR sequence (renders/<scene>/<scene>.<frame>.exr)")
    render.add_argument("scene", metavar="SCENE", help="the scene file (.toml)")
    render_options(render, "frames to render (default: the scene's)")
    render.add_argument("--out", metavar="DIR", help="output folder (default: renders/<scene>/)")
    variant_option(render)
    render.add_argument(
        "--denoise",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="denoise with Open Image Denoise, keeping the raw image in the noisy layer (default: the scene's render.denoise)",
    )
    atlas_option(render)
    cache_options(render)
    render.add_argument("--force", action="store_true", help="re-render frames that are already up to date")
    render.add_argument("--json", action="store_true", help="print one JSON line at the end instead of the summary")
    render.add_argument("--workers", type=positive_int, metavar="N", help="render on a local Dask cluster of N worker processes")
    render.add_argument("--scheduler", metavar="ADDRESS", help="render on a running Dask cluster (tcp://host:8786)")
    quiet_option(render)
    render.set_defaults(run=command_render)

    validate = commands.add_parser("validate", help="check scene files; print every problem and exit 2 if any")
    validate.add_argument("scenes", nargs="+", metavar="SCENE", help="scene files (.toml)")
    atlas_option(validate)
    cache_options(validate)
    validate.set_defaults(run=command_validate)

    environment = commands.add_parser(
        "environment",
        help="write an HDR environment map crackle makes itself",
        description="Write the studio environment (soft boxes on a dim cyclorama) as a latitude-longitude EXR, +z up.",
    )
    environment.add_argument("kind", choices=("studio",), help="which environment (the studio: soft boxes)")
    environment.add_argument("-o", "--output", required=True, metavar="FILE.exr", help="the EXR to write")
    environment.add_argument("--resolution", type=wxh, default=(512, 256), metavar="WxH", help="pixels (default 512x256)")
    environment.set_defaults(run=command_environment)
