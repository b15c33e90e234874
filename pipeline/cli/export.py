"""``crackle export``: what a scene's frames rendered, as a USD stage or a folder of meshes."""

from __future__ import annotations

import argparse
import json
import sys
import time as clock
from pathlib import Path

from pipeline.cli.options import atlas_option, cache_options, frame_range, quiet_option, variant_option, wxh
from pipeline.cli.output import atlas_of, check_writable_folder, progress_for, size_text, stage_cache

#: What ``--format`` takes: a USD stage (``-o`` a file), or per-frame meshes (``-o`` a folder).
FORMATS = ("usd", "ply", "obj", "glb")


def command_export(arguments: argparse.Namespace) -> int:
    from pipeline.export.shot import MESH_FORMATS, ExportError
    from pipeline.scene.model import SceneError
    from pipeline.stages.graph import SceneGraph, checked_scene

    began = clock.perf_counter()
    output = Path(arguments.output)
    if arguments.format == "usd":
        from pipeline.export.usd import USD_SUFFIXES, check_texture_folder, texture_folder

        if output.suffix.lower() not in USD_SUFFIXES:
            raise ExportError(
                f"-o {output}: a USD stage ends in {', '.join(USD_SUFFIXES)}; "
                f"for meshes give --format {' or '.join(MESH_FORMATS)}"
            )
        if output.is_dir():
            raise ExportError(f"-o {output}: is a folder; give a file name such as {output / 'shot.usdc'}")
        check_texture_folder(texture_folder(output))
        check_writable_folder(output.absolute().parent, "-o")
    else:
        if output.exists() and not output.is_dir():
            raise ExportError(f"-o {output}: --format {arguments.format} writes a folder of meshes; {output} is a file")
        check_writable_folder(output, "-o")
    cache = stage_cache(arguments)
    atlas = atlas_of(arguments)
    scene = checked_scene(Path(arguments.scene), atlas, cache)
    first, last = arguments.frames or scene.render.frames
    numbers = list(range(first, last + 1))
    graph = SceneGraph(scene, atlas, cache)
    progress = progress_for(arguments)

    def objects_at(frame: int, rest: bool = False) -> tuple[tuple, dict]:
        """Every object at ``frame`` and the pieces' transforms: with ``rest``, a broken object
        after its break is its pieces as they were then, moved by the transforms (USD); without,
        moved already (mesh files)."""
        time, objects, transforms = scene.frame_time(frame), [], {}
        try:
            for index, spec in enumerate(scene.objects):
                if rest and spec.breaking is not None and time >= spec.breaking.time:
                    objects.append(graph.rest_frame(index))
                    transforms[spec.name] = graph.simulation(index).transforms(graph.sample_frame(index, time))
                else:
                    objects.append(graph.object_at(index, frame))
        except SceneError as error:
            raise graph.every_problem(error) from None
        return tuple(objects), transforms

    if arguments.format == "usd":
        from pipeline.export.usd import SKY_SIZE, ShotFrame, write_stage

        environment_image = None
        if scene.environment.type == "sunsky":
            # USD has no sky model: the sky is baked into a latitude-longitude map by the renderer.
            from pipeline.render.variants import choose_variant

            environment_image = graph.environment_map(choose_variant(arguments.variant or scene.render.variant), SKY_SIZE)

        frames = (ShotFrame(frame, scene.frame_time(frame), *objects_at(frame, rest=True)) for frame in numbers)
        summary = write_stage(
            output, scene, frames, len(numbers), arguments.resolution or scene.render.resolution, environment_image, progress
        )
        files = [summary.path, *summary.files]
        triangles = summary.triangles
    else:
        from pipeline.export.shot import export_mesh, write_mesh_frame

        files, triangles = [], {spec.name: [] for spec in scene.objects}
        for done, frame in enumerate(numbers, 1):
            for item in objects_at(frame)[0]:
                shape = export_mesh(item)
                files.append(write_mesh_frame(output, item.name, frame, arguments.format, shape))
                triangles[item.name].append(int(len(shape.faces)))
            progress(done, len(numbers), f"frame {frame}")
    cache.record_run("export", graph.cache.stats.as_dict())
    stats = graph.cache.stats.as_dict().get("frame_geometry", {})
    size = sum(file.stat().st_size for file in files)
    report = {
        "command": "export",
        "scene": str(arguments.scene),
        "output": str(output),
        "format": arguments.format,
        "frames": [first, last],
        "files": len(files),
        "bytes": size,
        "seconds": round(clock.perf_counter() - began, 3),
        "frames_from_cache": int(stats.get("hits", 0)),
        "frames_carved": int(stats.get("misses", 0)),
        "triangles": triangles,
    }
    if arguments.json:
        print(json.dumps(report))
    else:
        print(
            f"wrote {output} ({arguments.format}, frames {first}-{last}, {len(files)} files, {size_text(size)}, "
            f"{report['seconds']:.1f} s; {report['frames_from_cache']} object frames from the cache, "
            f"{report['frames_carved']} carved)"
        )
    if not arguments.quiet and arguments.format == "usd" and len(files) > 1:
        print(f"  textures beside it in {files[1].parent}", file=sys.stderr)
    return 0


def register(commands: argparse._SubParsersAction) -> None:
    export = commands.add_parser(
        "export",
        help="write what a scene's frames render as a USD stage (or a folder of per-frame meshes)",
        description="Export a scene's frames exactly as they render: each object's mesh per frame as time "
        "samples (the crack walls a GeomSubset 'crack' with the crack material), UsdPreviewSurface materials "
        "with crackle's fields beside them, the camera and the lights; frames come from the stage cache when a "
        "render made them. --format ply, obj or glb writes <object>.<frame>.<format> files into a folder instead.",
    )
    export.add_argument("scene", metavar="SCENE", help="the scene file (.toml)")
    export.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="OUT.usda|.usdc|.usd|DIR",
        help="the stage (or, with --format ply|obj|glb, a folder)",
    )
    export.add_argument("--frames", type=frame_range, metavar="A-B", help="frames to export (default: the scene's)")
    export.add_argument(
        "--format", choices=FORMATS, default="usd", help="usd (the default: one stage), or per-frame ply, obj or glb meshes"
    )
    export.add_argument(
        "--resolution", type=wxh, metavar="WxH", help="the film the camera's aperture is shaped for (default: the scene's)"
    )
    variant_option(export)
    atlas_option(export)
    cache_options(export)
    export.add_argument("--json", action="store_true", help="print one JSON line at the end instead of the summary")
    quiet_option(export)
    export.set_defaults(run=command_export)
