"""The ``crackle`` command line.

Every :class:`~pipeline.errors.CrackleError` ends as ``crackle: error: ...`` on stderr and
exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pipeline import __version__
from pipeline.errors import CrackleError


def _atlas(arguments: argparse.Namespace):  # -> Atlas; imported lazily to keep --help fast
    from pipeline.crack.atlas import Atlas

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
    from pipeline.crack.drawing import draw_template

    template = _atlas(arguments).load(arguments.template)
    output = Path(arguments.output)
    if output.suffix.lower() != ".png":
        raise CrackleError(f"-o {output}: the picture is a PNG; give a file name ending in .png")
    draw_template(template, output)
    print(f"wrote {output} ({template.key}: {template.pattern.node_count} nodes, {template.pattern.arc_count} arcs)")
    return 0


def command_atlas_build(arguments: argparse.Namespace) -> int:
    from pipeline.crack.atlas import build_atlas, read_recipes

    atlas = _atlas(arguments)
    recipes_path = Path(arguments.recipes) if arguments.recipes else atlas.root / "recipes.toml"
    started = time.perf_counter()
    paths = build_atlas(read_recipes(recipes_path), atlas)
    for path in paths:
        print(f"wrote {path}")
    print(f"built {len(paths)} templates from {recipes_path} in {time.perf_counter() - started:.2f} s")
    return 0


def _vector(text: str, size: int = 3) -> np.ndarray:
    """``"X,Y,Z"`` as a float array (argparse type)."""
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        values = []
    from pipeline.validation import MAX_MAGNITUDE

    if len(values) != size or not all(np.isfinite(values)) or max(map(abs, values), default=0) > MAX_MAGNITUDE:
        raise argparse.ArgumentTypeError(f"expected {size} comma-separated numbers of magnitude at most "
                                         f"{MAX_MAGNITUDE:g}, got {text[:80]!r}")
    return np.array(values)


def _crack_options(parser: argparse.ArgumentParser) -> None:
    """The fields of a scene's ``[[objects.cracks]]`` table that ``carve`` and ``grow`` take as
    options (same names, same meaning), so a crack carved here is the one a scene renders."""
    parser.add_argument("--scale", type=_positive, help="object units per pattern unit (default: 0.25 of the "
                        "mesh's bounding-box diagonal, so a template spans about half the object)")
    parser.add_argument("--depth", type=_positive, metavar="D", help="make the deepest cross section this deep (object units)")
    parser.add_argument("--width", type=_positive, metavar="W", help="make the widest cross section this wide (object units)")
    parser.add_argument("--seed", type=int, help="re-synthesize the template from its recipe with this seed")
    parser.add_argument("--carrier", action="store_true", help="map onto a smooth carrier surface (bumpy meshes)")
    parser.add_argument("--repair", action="store_true", help="close an open mesh first: join rim points on one spot, "
                        "cap holes with flat fans")
    parser.add_argument("--no-resample", action="store_true", help="skip the adaptive resampling of the skeleton")
    timing = parser.add_mutually_exclusive_group()
    timing.add_argument("--duration", type=_positive, metavar="S", help="seconds from --start-time until the crack "
                        "reaches its farthest node (default 1)")
    timing.add_argument("--speed", type=_positive, metavar="V", help="propagation speed, object units per second "
                        "(instead of --duration)")
    parser.add_argument("--growth-time", type=_positive, metavar="TAU", help="seconds a cross section takes to grow (default 0.25)")
    parser.add_argument("--start-time", type=_finite, metavar="T", help="seconds at which the crack starts (default 0)")


def _crack_spec(arguments: argparse.Namespace, grows: bool):  # -> CrackSpec
    """The crack ``carve`` and ``grow`` describe with their options: the same type a scene's
    ``[[objects.cracks]]`` table loads into, prepared by the same code."""
    from pipeline.scene.model import CrackSpec

    def triple(vector: np.ndarray | None) -> tuple[float, ...] | None:
        return None if vector is None else tuple(float(v) for v in vector)

    start = arguments.start_time if arguments.start_time is not None else (0.0 if grows else None)
    return CrackSpec(template=arguments.template, template_file=None, at=triple(arguments.at), ray=triple(arguments.ray),
                     toward=triple(arguments.toward), scale=arguments.scale, seed=arguments.seed, speed=arguments.speed,
                     growth_time=arguments.growth_time, start_time=start, carrier=arguments.carrier,
                     resample=not arguments.no_resample, depth=arguments.depth, width=arguments.width,
                     duration=arguments.duration)


@contextlib.contextmanager
def _options_named(mesh: str):
    """Report a crack's setup problems under the command-line option that caused them."""
    from pipeline.errors import CrackSetupError

    try:
        yield
    except CrackSetupError as error:
        option = "--" + error.field.replace("_", "-")
        raise CrackleError([f"{mesh}: {option}: {_as_options(p)}" for p in error.problems]) from None


def _as_options(problem: str) -> str:
    """A scene-worded hint (``ray = [5.0, 5.0, 5.0, -0.86, -1.0, -1.0]``) as the option to type
    (``--ray=5.0,5.0,5.0,-0.86,-1.0,-1.0``)."""
    import re

    return re.sub(r"\b(ray|at|toward) = \[([^\]]*)\]", lambda m: f"--{m.group(1)}={m.group(2).replace(' ', '')}", problem)


#: Below this share of its length opened, ``carve --check-volume`` says the crack is buried.
OPENED_NOTICE = 0.95


#: Options that describe a crack: a scene's carve takes its cracks from the scene instead.
CRACK_OPTIONS = ("template", "at", "ray", "toward", "scale", "depth", "width", "seed", "speed", "duration", "growth_time",
                 "start_time", "time", "volume_out", "skeleton_out")


def command_carve(arguments: argparse.Namespace) -> int:
    from pipeline.geometry.mesh_files import check_output_path, write_mesh
    from pipeline.stages.cracking import crack_object

    if Path(arguments.mesh).suffix.lower() == ".toml":
        return _carve_scene_frame(arguments)
    for option in (arguments.scene_object, arguments.frame):
        if option is not None:
            raise CrackleError(f"{arguments.mesh}: --object and --frame take a scene file (.toml), not a mesh")
    if arguments.object_space:
        raise CrackleError(f"{arguments.mesh}: --object-space takes a scene file (.toml); a mesh is carved in its own space")
    missing = [f"--{name}" for name in ("template", "toward") if getattr(arguments, name) is None]
    if arguments.at is None and arguments.ray is None:
        missing.append("--at or --ray")
    if missing:
        raise CrackleError(f"{arguments.mesh}: carving a mesh needs {', '.join(missing)} (or give a scene file, "
                           "whose crack it is)")
    output = check_output_path(Path(arguments.output))
    for extra in (arguments.volume_out, arguments.skeleton_out):
        if extra:
            check_output_path(Path(extra))
    spec = _crack_spec(arguments, grows=arguments.time is not None)
    with _options_named(arguments.mesh):
        result = crack_object(Path(arguments.mesh), spec, atlas=_atlas(arguments), repair=arguments.repair,
                              time_s=arguments.time)
    for line in result.notices:
        print(f"crackle: {line}", file=sys.stderr)
    write_mesh(output, result.cracked.vertices, result.cracked.faces, result.cracked.crack)
    if arguments.volume_out and len(result.volume.faces):
        # Exactly the mesh that was subtracted (one closed mesh, junction solids included).
        vertices, faces = result.volume_mesh()
        write_mesh(Path(arguments.volume_out), vertices, faces)
    if arguments.skeleton_out and result.skeleton.arcs:
        vertices, faces = result.skeleton_mesh()
        write_mesh(Path(arguments.skeleton_out), vertices, faces)
    summary = {"command": "carve", "output": str(output), **result.summary()}
    status = 0
    if arguments.check_volume:
        from pipeline.geometry.weld import WELD_TOLERANCE, weld_report
        from pipeline.geometry.solid_check import crossing_pairs

        started = time.perf_counter()
        volume = result.volume
        report = crossing_pairs(volume.vertices, volume.faces, volume.parts)
        check = report.summary(int(volume.parts.max()) + 1 if len(volume.parts) else 0)
        check["seconds"] = round(time.perf_counter() - started, 4)
        summary["volume_check"] = check
        # Where the crack breaks the surface, by rays down its tubes onto the output (issue 9).
        opened = result.opened_share()
        summary["opened_share"] = round(opened, 4)
        if opened < OPENED_NOTICE:
            print(f"crackle: the crack breaks the surface along {opened:.1%} of its length only; the rest is buried "
                  f"under it", file=sys.stderr)
        # What an importer's weld (points closer than 1e-7 of the object's size) would do to the
        # output, counted independently of the carve that made it weld-safe (issue 10, section 5).
        cracked = result.cracked
        weld = weld_report(cracked.vertices, cracked.faces, WELD_TOLERANCE * result.mesh.scale)
        summary["output_weld"] = weld.summary()
        if not weld.safe:
            print(f"crackle: the output is not safe to weld at 1e-7 of the object's size: {weld.close_groups} groups "
                  f"of points closer than that, {weld.zero_area_faces} zero-area faces", file=sys.stderr)
            status = 1
        if not report.valid:
            print(f"crackle: the carving volume is not a valid solid: {check['self_intersecting_parts']} of its "
                  f"{check['parts']} parts cross themselves, {check['overlapping_part_pairs']} pairs of parts overlap "
                  f"({check['crossing_triangle_pairs']} crossing triangle pairs); the carved volume may be wrong there",
                  file=sys.stderr)
            status = 1
    print(json.dumps(summary))
    return status


def _carve_scene_frame(arguments: argparse.Namespace) -> int:
    """``crackle carve SCENE --object NAME --frame N -o OUT``: write the mesh frame ``N`` rendered
    for that object (its surface, then its crack walls, flagged), world space or ``--object-space``,
    through the stage cache (a frame already rendered is read, not carved again)."""
    from pipeline.geometry.mesh_files import check_output_path, write_mesh
    from pipeline.geometry.object_frame import apply_transform
    from pipeline.stages.graph import SceneGraph, checked_scene

    scene_path = Path(arguments.mesh)
    given = [f"--{name.replace('_', '-')}" for name in CRACK_OPTIONS if getattr(arguments, name, None) is not None]
    given += [f"--{name.replace('_', '-')}" for name in ("carrier", "repair", "no_resample", "check_volume")
              if getattr(arguments, name)]
    if given:
        raise CrackleError(f"{scene_path}: {', '.join(given)}: a scene's carve takes its cracks from the scene; remove "
                           "them (or edit the scene)")
    output = check_output_path(Path(arguments.output))
    cache = _stage_cache(arguments)
    atlas = _atlas(arguments)
    scene = checked_scene(scene_path, atlas, cache)
    names = [spec.name for spec in scene.objects]
    if arguments.scene_object is None:
        raise CrackleError(f"{scene_path}: give --object NAME, one of {', '.join(names)}")
    if arguments.scene_object not in names:
        from pipeline.validation import did_you_mean

        raise CrackleError(f"{scene_path}: --object {arguments.scene_object!r}: no such object"
                           f"{did_you_mean(arguments.scene_object, names)}; the scene has {', '.join(names)}")
    index = names.index(arguments.scene_object)
    frame = scene.render.frames[1] if arguments.frame is None else arguments.frame
    graph = SceneGraph(scene, atlas, cache)
    try:
        posed = graph.object_at(index, frame)
    except CrackleError as error:
        from pipeline.scene.model import SceneError

        raise graph.every_problem(error) if isinstance(error, SceneError) else error from None
    surface, crack = posed.surface, posed.crack
    vertices = np.concatenate([surface.vertices, crack.vertices])
    faces = np.concatenate([surface.faces, crack.faces + len(surface.vertices)])
    flags = np.concatenate([np.zeros(len(surface.faces), bool), np.ones(len(crack.faces), bool)])
    if arguments.object_space:
        vertices = apply_transform(np.linalg.inv(scene.objects[index].to_world()), vertices)
    write_mesh(output, vertices, faces, flags)
    cache.record_run("carve", graph.cache.stats.as_dict())
    stats = graph.cache.stats.as_dict().get("frame_geometry", {})
    print(json.dumps({"command": "carve", "scene": str(scene_path), "object": arguments.scene_object, "frame": frame,
                      "time": scene.frame_time(frame), "output": str(output),
                      "space": "object" if arguments.object_space else "world",
                      "triangles": int(len(faces)), "crack_triangles": int(len(crack.faces)),
                      "from_cache": bool(stats.get("hits", 0)) and not stats.get("misses", 0)}))
    return 0


def _frames(text: str) -> tuple[int, int]:
    """``"A-B"`` (inclusive, A <= B, both >= 0) or a single frame ``"A"`` (argparse type)."""
    parts = text.split("-")
    try:
        first, last = (int(parts[0]), int(parts[-1])) if len(parts) in (1, 2) else (None, None)
    except ValueError:
        first, last = None, None
    if first is None or last is None or first < 0 or last < first:
        raise argparse.ArgumentTypeError(f"expected a frame range A-B with 0 <= A <= B, got {text!r}")
    from pipeline.validation import frame_range_problem

    problem = frame_range_problem(first, last)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return first, last


def _frame_number(text: str) -> int:
    """A frame number ``N >= 0`` (argparse type)."""
    first, last = _frames(text)
    if first != last:
        raise argparse.ArgumentTypeError(f"expected one frame number, got {text!r}")
    return first


def _finite(text: str) -> float:
    from pipeline.validation import MAX_MAGNITUDE

    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text[:80]!r}")
    if abs(value) > MAX_MAGNITUDE:
        raise argparse.ArgumentTypeError(f"expected a number of magnitude at most {MAX_MAGNITUDE:g}, got {text[:80]!r}")
    return value


def _positive(text: str) -> float:
    from pipeline.validation import MAX_MAGNITUDE, MIN_POSITIVE

    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text[:80]!r}")
    if not MIN_POSITIVE <= value <= MAX_MAGNITUDE:
        raise argparse.ArgumentTypeError(f"expected a number from {MIN_POSITIVE:g} to {MAX_MAGNITUDE:g}, got {text[:80]!r}")
    return value


class Progress:
    """Progress of long work on stderr: a tqdm bar on a terminal (redrawn in place, with rate and
    time left), one plain line per step otherwise (render farms and CI logs read those, and a
    redrawn bar would write a line per redraw there), nothing when ``quiet``.

    Called as ``progress(done, total, message)`` after each step; the bar closes at ``total``.
    """

    def __init__(self, quiet: bool = False, stream=None) -> None:
        self.quiet = quiet
        self.stream = stream or sys.stderr
        self._bar = None

    def __call__(self, done: int, total: int, message: str) -> None:
        if self.quiet:
            return
        if not self.stream.isatty():
            print(f"{done}/{total} {message}", file=self.stream, flush=True)
            return
        from tqdm import tqdm

        if self._bar is None or self._bar.total != total or done < self._bar.n:
            self.close()
            self._bar = tqdm(total=total, file=self.stream, unit="step", dynamic_ncols=True, leave=True)
        self._bar.set_postfix_str(message, refresh=False)
        self._bar.update(done - self._bar.n)
        if done >= total:
            self.close()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _progress(arguments: argparse.Namespace) -> Progress:
    return Progress(getattr(arguments, "quiet", False))


def command_grow(arguments: argparse.Namespace) -> int:
    from pipeline.geometry.mesh_files import load_mesh, write_mesh
    from pipeline.stages.cracking import grown_frames, prepare_crack

    started = time.perf_counter()
    out_dir = Path(arguments.output)
    if out_dir.exists() and not out_dir.is_dir():
        raise CrackleError(f"-o {out_dir}: exists and is not a folder; give a folder for the frames")
    _check_writable_folder(out_dir, "-o")
    loaded = load_mesh(Path(arguments.mesh), repair=arguments.repair)
    mesh = loaded.mesh
    if loaded.flipped:
        print(f"crackle: {arguments.mesh}: the mesh was inside out; it has been turned the right way", file=sys.stderr)
    if loaded.repair_notice:
        print(f"crackle: {arguments.mesh}: {loaded.repair_notice}", file=sys.stderr)
    with _options_named(arguments.mesh):
        crack = prepare_crack(mesh, _crack_spec(arguments, grows=True), _atlas(arguments))
    timing = crack.timing
    prepared = time.perf_counter()
    first, last = arguments.frames
    frames = list(range(first, last + 1))
    times = [frame / arguments.fps for frame in frames]
    stem = Path(arguments.mesh).stem
    progress = _progress(arguments)
    written: list[Path] = []
    per_frame: list[float] = []
    for number, frame in zip(frames, grown_frames(mesh, crack, times)):
        path = write_mesh(out_dir / f"{stem}.{number:04d}.ply", frame.cracked.vertices, frame.cracked.faces, frame.cracked.crack)
        written.append(path)
        per_frame.append(frame.seconds["total"])
        progress(len(written), len(frames), f"frame {number} t={frame.time:.3f}s {frame.cracked.triangle_count} triangles")
    total = time.perf_counter() - started
    if arguments.json:
        print(json.dumps({"command": "grow", "output": str(out_dir), "frames": {"written": len(written)},
                          "crack": {"start": round(float(timing.start[0]), 6), "end": round(float(timing.end_time), 6)},
                          "seconds": {"prepare": round(prepared - started, 4), "frames": round(float(np.sum(per_frame)), 4),
                                      "total": round(total, 4)}}))
        return 0
    print(f"wrote {len(written)} frames to {out_dir}/ ({written[0].name} .. {written[-1].name}); "
          f"crack from t={timing.start[0]:.3f}s to t={timing.end_time:.3f}s; "
          f"{np.mean(per_frame):.3f} s per frame, {total:.1f} s in all")
    return 0


def _resolution(text: str) -> tuple[int, int]:
    try:
        width, height = (int(part) for part in text.lower().split("x"))
    except ValueError:
        width = height = 0
    if not (0 < width <= 16384 and 0 < height <= 16384):
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, e.g. 640x360, got {text!r}")
    return width, height


def _check_writable_folder(folder: Path, option: str) -> None:
    """Fail before any work when ``folder`` (or the nearest existing folder above it) cannot be
    written: finding out after the geometry and the first render wastes minutes."""
    from pipeline.atomic import writable_problem

    problem = writable_problem(folder)
    if problem:
        raise CrackleError(f"{option} {folder}: {problem}; choose another folder")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 0 < value <= 2**31 - 1:
        raise argparse.ArgumentTypeError(f"expected a whole number > 0 (at most {2**31 - 1}), got {text[:80]!r}")
    return value


def command_validate(arguments: argparse.Namespace) -> int:
    from pipeline.stages.graph import SceneGraph, checked_scene

    problems: list[str] = []
    cache = _stage_cache(arguments)
    for path in arguments.scenes:
        try:
            # The geometry checks (meshes, anchors, spans) are the render's own preparation: what
            # validates renders. Through the cache, so a render right after starts with it done.
            scene = checked_scene(Path(path), _atlas(arguments), cache, geometry=True)
            print(f"{path}: ok ({len(scene.objects)} objects, frames {scene.render.frames[0]}-{scene.render.frames[1]})")
            _print_schedule(SceneGraph(scene, _atlas(arguments), cache), sys.stdout)
        except CrackleError as error:
            problems.extend(error.problems)
    cache.record_run("validate")
    if problems:
        raise CrackleError(problems)
    return 0


def _print_schedule(graph, stream, quiet: bool = False) -> None:  # graph: SceneGraph
    """Each crack's start and completion (seconds and frames), and warnings about them (measured
    against the scene's frames) on stderr."""
    from pipeline.stages.graph import schedule_report

    lines, warnings = schedule_report(graph.schedule(), graph.scene.render.frames, graph.scene.render.fps)
    for line in [] if quiet else lines:
        print(f"  {line}", file=stream)
    for warning in warnings:
        print(f"crackle: warning: {graph.scene.path}: {warning}", file=sys.stderr)


def _stage_cache(arguments: argparse.Namespace):  # -> StageCache
    from pipeline.stages.cache import StageCache, default_cache_root

    if getattr(arguments, "no_cache", False):
        return StageCache(None)
    root = Path(arguments.cache) if getattr(arguments, "cache", None) else default_cache_root()
    return StageCache(root, warn=lambda message: print(f"crackle: warning: {message}", file=sys.stderr))


def command_render(arguments: argparse.Namespace) -> int:
    from pipeline.render.variants import choose_variant
    from pipeline.scene.model import SceneError
    from pipeline.stages.graph import checked_scene
    from pipeline.stages.sequence import render_sequence

    cache = _stage_cache(arguments)
    scene = checked_scene(Path(arguments.scene), _atlas(arguments), cache)
    frames = arguments.frames or scene.render.frames
    out_dir = Path(arguments.out) if arguments.out else Path("renders") / scene.name
    if out_dir.exists() and not out_dir.is_dir():
        raise CrackleError(f"--out {out_dir}: exists and is not a folder")
    if arguments.resolution:
        from pipeline.scene.loader import film_problem

        problem = film_problem(*arguments.resolution, list(scene.render.aovs))
        if problem:
            raise CrackleError(f"--resolution: {problem}")
    _check_writable_folder(out_dir, "--out")
    from pipeline.stages.graph import SceneGraph

    schedule = SceneGraph(scene, _atlas(arguments), cache)
    try:
        _print_schedule(schedule, sys.stderr, arguments.quiet)
    except CrackleError as error:  # a geometry problem: every one of them, as validate reports them
        raise schedule.every_problem(error) if isinstance(error, SceneError) else error from None
    variant = choose_variant(arguments.variant or scene.render.variant)
    from pipeline.stages.sequence import SequenceWriteError

    try:
        if arguments.workers or arguments.scheduler:
            from pipeline.stages.farm import render_on_cluster

            summary = render_on_cluster(Path(arguments.scene), frames, out_dir, variant, arguments.resolution,
                                        arguments.spp, arguments.denoise, cache.root, _atlas(arguments).root,
                                        arguments.force, workers=arguments.workers, scheduler=arguments.scheduler,
                                        progress=_progress(arguments))
        else:
            summary = render_sequence(scene, frames, out_dir, variant, arguments.resolution, arguments.spp,
                                      _atlas(arguments), _progress(arguments), arguments.denoise, cache=cache, force=arguments.force,
                                      keep_going=True)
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


def command_cache_info(arguments: argparse.Namespace) -> int:
    info = _stage_cache(arguments).info()
    if arguments.json:
        print(json.dumps(info))
        return 0
    print(f"cache: {info['root']} ({_size(info['bytes'])})")
    for stage, row in sorted(info["stages"].items()):
        print(f"  {stage:<16} {row['entries']:>7} entries  {_size(row['bytes']):>10}")
    last = info["last_run"]
    if last:
        print(f"last run: crackle {last.get('command')} at {last.get('finished')}")
        for stage, numbers in sorted(last.get("stages", {}).items()):
            print(f"  {stage:<16} {numbers.get('hits', 0):>7} hits  {numbers.get('misses', 0):>7} misses  "
                  f"{numbers.get('seconds', 0.0):9.2f} s computing")
    return 0


def _removal_report(what: str, removal) -> int:  # removal: pipeline.stages.cache.Removal
    print(what)
    if removal.failed:
        print(f"crackle: error: could not remove {removal.failed} entries ({_size(removal.failed_bytes)}): "
              f"{removal.reason}; is the cache read-only?", file=sys.stderr)
        return 1
    return 0


def command_cache_prune(arguments: argparse.Namespace) -> int:
    from pipeline.stages.cache import parse_size

    limit = parse_size(arguments.max_size)
    cache = _stage_cache(arguments)
    removal = cache.prune(limit)
    return _removal_report(f"removed {removal.removed} entries ({_size(removal.removed_bytes)}) from {cache.root}, least "
                           f"recently used first; the cache now holds {_size(sum(e[2] for e in cache.entries()))} "
                           f"(limit {_size(limit)})", removal)


def command_cache_clear(arguments: argparse.Namespace) -> int:
    cache = _stage_cache(arguments)
    removal = cache.clear()
    return _removal_report(f"cleared {cache.root}: removed {removal.removed} entries ({_size(removal.removed_bytes)})",
                           removal)


def _size(count: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if count < 1024 or unit == "GiB":
            return f"{count:.0f} {unit}" if unit == "B" else f"{count:.1f} {unit}"
        count /= 1024
    return f"{count} B"


def _cache_options(parser: argparse.ArgumentParser, can_turn_off: bool = True) -> None:
    parser.add_argument("--cache", metavar="DIR", help="stage cache folder (default: $CRACKLE_CACHE, else "
                        "$XDG_CACHE_HOME/crackle, else ~/.cache/crackle)")
    if can_turn_off:
        parser.add_argument("--no-cache", action="store_true", help="compute every stage, store nothing")


def command_diff(arguments: argparse.Namespace) -> int:
    from pipeline.check.diff import Thresholds, diff, report_table

    thresholds = Thresholds().with_overrides(arguments.threshold or [])
    if arguments.output:
        _check_writable_folder(Path(arguments.output), "-o")
    if arguments.report:
        _check_writable_folder(Path(arguments.report), "--report")
    report = diff(Path(arguments.reference), Path(arguments.test), thresholds, Path(arguments.output) if arguments.output else None,
                  report_to=Path(arguments.report) if arguments.report else None)
    print(json.dumps(report.as_dict(), allow_nan=False) if arguments.json else report_table(report))
    if arguments.report and not arguments.json:
        print(f"report: {Path(arguments.report) / 'index.html'}")
    return 0 if report.passed else 1


def _reference_scene(arguments: argparse.Namespace):  # -> (scene, folder, variant)
    from pipeline.check.reference import default_reference_folder
    from pipeline.render.variants import choose_variant
    from pipeline.stages.graph import checked_scene

    scene = checked_scene(Path(arguments.scene), _atlas(arguments), _stage_cache(arguments))
    folder = Path(arguments.reference) if arguments.reference else default_reference_folder(scene)
    return scene, folder, choose_variant(arguments.variant or scene.render.variant)


def command_reference_bless(arguments: argparse.Namespace) -> int:
    from pipeline.check.reference import PROVENANCE, ReferenceSettings, bless, read_provenance, settings_of
    from pipeline.render.variants import choose_variant

    scene, folder, _ = _reference_scene(arguments)
    if folder.exists() and not folder.is_dir():
        raise CrackleError(f"--reference {folder}: exists and is not a folder")
    _check_writable_folder(folder, "--reference")
    given = ReferenceSettings(arguments.frames or (), arguments.resolution, arguments.spp, arguments.denoise,
                              arguments.variant, arguments.seed)
    existing = (folder / PROVENANCE).is_file()
    if existing:
        given = given.or_else(settings_of(read_provenance(scene, folder)))  # what is not given stays the set's own
    settings = given.or_else(ReferenceSettings(scene.render.frames))
    variant = choose_variant(settings.variant or scene.render.variant)
    provenance = bless(scene, folder, settings, variant, _atlas(arguments), _stage_cache(arguments))
    frames = settings.frames
    if int(provenance["recorded"]["spp"] or 0) < 16:
        print(f"crackle: warning: {provenance['recorded']['spp']} spp: each pixel's noise is then estimated from "
              "so few samples that checks against this set miss real changes; bless with --spp 16 or more", file=sys.stderr)
    recorded = provenance["settings"]
    kept = " (the set's own settings where none were given)" if existing else ""
    print(f"blessed {frames[1] - frames[0] + 1} frame(s) of {scene.name} in {folder}/ at {recorded['resolution'][0]}x"
          f"{recorded['resolution'][1]}, {recorded['spp']} spp, {provenance['recorded']['variant']}, seed "
          f"{recorded['seed']}{kept}; provenance in {folder}/provenance.json")
    return 0


def command_reference_check(arguments: argparse.Namespace) -> int:
    from pipeline.check.diff import Thresholds, report_table
    from pipeline.check.reference import bless_command, check, settings_of

    scene, folder, variant = _reference_scene(arguments)
    if arguments.seed is not None:  # the same picture with other noise: what the thresholds must pass
        scene = dataclasses.replace(scene, seed=arguments.seed)
    thresholds = Thresholds().with_overrides(arguments.threshold or [])
    for option, value in (("-o", arguments.output), ("--report", arguments.report)):
        if value:
            _check_writable_folder(Path(value), option)
    report, provenance = check(scene, folder, variant, _atlas(arguments), _stage_cache(arguments), thresholds,
                               Path(arguments.output) if arguments.output else None,
                               report_to=Path(arguments.report) if arguments.report else None,
                               frames=arguments.frames)
    print(json.dumps(report.as_dict(), allow_nan=False) if arguments.json else report_table(report))
    if arguments.report and not arguments.json:
        print(f"report: {Path(arguments.report) / 'index.html'}")
    if not report.passed:
        print(f"crackle: {scene.name} differs from its reference in {folder}/ (blessed {provenance['date']} with "
              f"{provenance['recorded']['variant']}); if the change is intended, bless it again: "
              f"{bless_command(scene, folder, settings_of(provenance))}", file=sys.stderr)
    return 0 if report.passed else 1


def command_preview(arguments: argparse.Namespace) -> int:
    from pipeline.preview import PreviewSettings, preview

    out = Path(arguments.output)
    _check_writable_folder(out.parent if str(out.parent) else Path("."), "-o")
    if out.exists() and out.is_dir():
        raise CrackleError(f"-o {out}: is a folder; give a file name ending in .png, .gif or .mp4")
    settings = PreviewSettings(arguments.layer, arguments.exposure, arguments.view, arguments.columns, arguments.fps)
    written = preview(Path(arguments.source), out, settings, arguments.sheet, arguments.frames, _progress(arguments))
    if arguments.json:
        print(json.dumps(written))
    else:
        print(f"wrote {written['output']}: {written['kind']} of {written['frames']} frame(s), "
              f"{written['size'][0]} x {written['size'][1]} pixels ({arguments.layer}, {arguments.view} view, "
              f"exposure {arguments.exposure:+g})")
    return 0


def command_wedge(arguments: argparse.Namespace) -> int:
    from pipeline.render.variants import choose_variant
    from pipeline.scene.wedge import parse_set, variations
    from pipeline.stages.wedge import render_wedge, validate_variations

    from pipeline.stages.graph import checked_scene

    fields = [parse_set(text) for text in arguments.set or []] + [parse_set(text, "--link") for text in arguments.link or []]
    atlas = _atlas(arguments)
    cache = _stage_cache(arguments)
    checked_scene(Path(arguments.scene), atlas, cache)  # the file itself first, its problems as every command words them
    made = variations(Path(arguments.scene), fields, atlas)
    scene = made[0].scene
    out_dir = Path(arguments.out) if arguments.out else Path("renders") / f"{scene.name}-wedge"
    if out_dir.exists() and not out_dir.is_dir():
        raise CrackleError(f"--out {out_dir}: exists and is not a folder")
    _check_writable_folder(out_dir, "--out")
    validate_variations(made, atlas, cache)  # every variation's geometry before anything renders
    frames = arguments.frames or (scene.render.frames[1], scene.render.frames[1])  # the last: the crack grown
    variant = choose_variant(arguments.variant or scene.render.variant)
    summary = render_wedge(made, frames, out_dir, variant, arguments.resolution, arguments.spp, atlas, cache, _progress(arguments),
                           arguments.force)
    cache.record_run("wedge", summary["cache"])
    if arguments.json:
        print(json.dumps(summary))
    else:
        stages = ", ".join(f"{name} {numbers.get('hits', 0)} hit(s) / {numbers.get('misses', 0)} computed"
                           for name, numbers in summary["cache"].items() if isinstance(numbers, dict))
        rendered = sum(v["rendered"] for v in summary["variations"])
        skipped = sum(v["skipped"] for v in summary["variations"])
        frames_said = (f"every one of the {skipped} frame(s) was up to date and skipped (--force renders them again)"
                       if not rendered else f"{rendered} frame(s) rendered, {skipped} up to date and skipped")
        print(f"wrote {len(made)} variation(s) of {scene.name} to {out_dir}/ (one folder each) and the contact sheet "
              f"{summary['sheet']} in {summary['seconds']:.1f} s; {frames_said}; cache: {stages}")
    return 0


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

    carve = commands.add_parser(
        "carve", help="crack a mesh: map a template onto it, sweep the carving volume, subtract it",
        description="Map an atlas template onto a closed mesh from an anchor and a direction, sweep its "
                    "profiles into a carving volume and carve it out. Prints one line of JSON.")
    carve.add_argument("mesh", metavar="MESH_OR_SCENE", help="closed triangle mesh (.off .ply .obj .stl .glb), or a "
                       "scene (.toml) with --object and --frame: the mesh that frame rendered")
    carve.add_argument("--template", metavar="MATERIAL/NAME")
    anchor = carve.add_mutually_exclusive_group()
    anchor.add_argument("--at", type=_vector, metavar="X,Y,Z", help="anchor point on the surface")
    anchor.add_argument("--ray", type=lambda t: _vector(t, 6), metavar="OX,OY,OZ,DX,DY,DZ",
                        help="anchor where this ray first hits the surface (e.g. a staff striking ice)")
    carve.add_argument("--toward", type=_vector, metavar="DX,DY,DZ",
                       help="direction of the pattern's reference axis (projected onto the surface)")
    _crack_options(carve)
    carve.add_argument("-o", "--output", required=True, metavar="OUT.ply|.obj|.glb")
    carve.add_argument("--object", dest="scene_object", metavar="NAME", help="with a scene: the object to write")
    carve.add_argument("--frame", type=_frame_number, metavar="N", help="with a scene: the frame (default: its last)")
    carve.add_argument("--object-space", action="store_true", help="with a scene: write the mesh in the object's own "
                       "space (default: world space, as rendered)")
    carve.add_argument("--volume-out", metavar="FILE", help="also write the carving volume, exactly as subtracted")
    carve.add_argument("--check-volume", action="store_true",
                       help="check the carving volume for self-intersections and overlaps (exact triangle tests, "
                            "independent of the Boolean engine); reported in the JSON line, exit 1 if any")
    carve.add_argument("--skeleton-out", metavar="FILE", help="also write the skeleton (as thin ribbons)")
    carve.add_argument("--json", action="store_true", help="the summary is always one JSON line; accepted for "
                       "symmetry with render and grow")
    carve.add_argument("--time", type=_finite, metavar="T", help="carve the crack as grown at T seconds (F(T))")
    _cache_options(carve)
    carve.add_argument("--atlas", metavar="DIR", help="atlas folder (default: $CRACKLE_ATLAS or the repository's atlas/)")
    carve.set_defaults(run=command_carve)

    grow = commands.add_parser(
        "grow", help="animate a growing crack: one cracked mesh per frame",
        description="Map a template once, then write the object cracked as the crack has grown at each "
                    "frame: DIR/<mesh>.<frame:04d>.ply.")
    grow.add_argument("mesh", metavar="MESH")
    grow.add_argument("--template", required=True, metavar="MATERIAL/NAME")
    grow_anchor = grow.add_mutually_exclusive_group(required=True)
    grow_anchor.add_argument("--at", type=_vector, metavar="X,Y,Z")
    grow_anchor.add_argument("--ray", type=lambda t: _vector(t, 6), metavar="OX,OY,OZ,DX,DY,DZ")
    grow.add_argument("--toward", type=_vector, required=True, metavar="DX,DY,DZ")
    grow.add_argument("--frames", type=_frames, required=True, metavar="A-B", help="frame range, inclusive")
    grow.add_argument("--fps", type=_positive, required=True, metavar="F", help="frames per second (frame n is at n / F s)")
    _crack_options(grow)
    grow.add_argument("-o", "--output", required=True, metavar="DIR/")
    grow.add_argument("--atlas", metavar="DIR")
    grow.add_argument("--json", action="store_true", help="print one JSON line at the end instead of the summary")
    grow.add_argument("-q", "--quiet", action="store_true", help="no progress lines (errors and warnings still)")
    grow.set_defaults(run=command_grow)

    environment = commands.add_parser("environment", help="write an HDR environment map crackle makes itself",
                                      description="Write the studio environment (soft boxes on a dim cyclorama) "
                                                  "as a latitude-longitude EXR, +z up.")
    environment.add_argument("kind", choices=("studio",))
    environment.add_argument("-o", "--output", required=True, metavar="FILE.exr")
    environment.add_argument("--resolution", type=_resolution, default=(512, 256), metavar="WxH")
    environment.set_defaults(run=command_environment)

    validate = commands.add_parser("validate", help="check scene files; print every problem and exit 2 if any")
    validate.add_argument("scenes", nargs="+", metavar="SCENE")
    validate.add_argument("--atlas", metavar="DIR")
    _cache_options(validate)
    validate.set_defaults(run=command_validate)

    difference = commands.add_parser(
        "diff", help="compare frames with reference frames (exit 0 all pass, 1 some differ, 2 bad input)",
        description="Compare two EXR frames, or two folders of frames matched by frame number: the beauty by "
                    "LDR-FLIP and relative MSE, albedo/N/depth by absolute error, the crack mask by IoU.")
    difference.add_argument("reference", metavar="REFERENCE", help="reference frame or folder")
    difference.add_argument("test", metavar="TEST", help="frame or folder to check")
    difference.add_argument("--json", action="store_true", help="one JSON object instead of the table")
    difference.add_argument("-o", "--output", metavar="DIR", help="write per-frame FLIP heat maps and "
                            "reference | test | error pictures (PNG) here")
    difference.add_argument("--report", metavar="DIR", help="write a self-contained HTML report here (DIR/index.html)")
    difference.add_argument("--threshold", action="append", metavar="NAME=VALUE",
                            help="override a threshold (repeatable): beauty.flip, beauty.rel_mse, albedo.tolerance, "
                                 "N.tolerance, depth.tolerance, data.share, crack.iou, crack.mad (plain frames); "
                                 "noise.alpha, noise.tolerance, noise.floor (frames with their noise: references)")
    difference.set_defaults(run=command_diff)

    reference = commands.add_parser("reference", help="reference sets: bless frames as right, check renders against them",
                                    description="A reference set is a folder of frames and their provenance.json.")
    reference_commands = reference.add_subparsers(dest="reference_command", metavar="ACTION", required=True)
    bless_parser = reference_commands.add_parser(
        "bless", help="render a scene's frames into its reference set",
        description="Render frames into a new reference set and swap it in whole. Into an existing set, every "
                    "setting not given (frames, resolution, spp, variant, seed, denoise) is the set's own.")
    check_parser = reference_commands.add_parser("check", help="render the reference's frames at its settings and compare "
                                                 "(exit 0 all pass, 1 some differ, 2 bad input or no reference)")
    for action in (bless_parser, check_parser):
        action.add_argument("scene", metavar="SCENE")
        action.add_argument("--reference", metavar="DIR", help="the set's folder (default: <scene folder>/references/<name>/)")
        action.add_argument("--variant", choices=("auto", "cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb"))
        action.add_argument("--atlas", metavar="DIR")
        _cache_options(action)
    bless_parser.add_argument("--frames", type=_frames, metavar="A-B", help="frames to bless (default: the scene's)")
    bless_parser.add_argument("--spp", type=_positive_int, metavar="N")
    bless_parser.add_argument("--resolution", type=_resolution, metavar="WxH")
    bless_parser.add_argument("--seed", type=int, metavar="N", help="the scene seed to render with (default: the set's, "
                              "else the scene's)")
    bless_parser.add_argument("--denoise", action=argparse.BooleanOptionalAction, default=None,
                              help="denoise the frames (default: the set's, else the scene's render.denoise)")
    bless_parser.set_defaults(run=command_reference_bless)
    check_parser.add_argument("--json", action="store_true")
    check_parser.add_argument("-o", "--output", metavar="DIR", help="heat maps and reference | test | error pictures")
    check_parser.add_argument("--threshold", action="append", metavar="NAME=VALUE", help="as for crackle diff")
    check_parser.add_argument("--report", metavar="DIR", help="write a self-contained HTML report here (DIR/index.html)")
    check_parser.add_argument("--frames", type=_frames, metavar="A-B", help="check only these of the set's frames")
    check_parser.add_argument("--seed", type=int, metavar="N", help="render with this scene seed instead: the same "
                              "picture with other noise, which must pass (a test of the thresholds)")
    check_parser.set_defaults(run=command_reference_check)

    look = commands.add_parser("preview", help="a tone-mapped PNG, a contact sheet or a movie (GIF, MP4) of EXR frames",
                               description="Show EXR frames: one frame as a PNG, a folder as a labelled contact "
                                           "sheet (--sheet) or as a movie (.gif, .mp4 through imageio-ffmpeg).")
    look.add_argument("source", metavar="SEQUENCE_OR_EXR", help="an EXR frame or a folder of frames")
    look.add_argument("-o", "--output", metavar="OUT.png|OUT.gif|OUT.mp4", required=True)
    look.add_argument("--sheet", action="store_true", help="a contact sheet of the frames, each labelled with its number")
    look.add_argument("--columns", type=_positive_int, metavar="N", help="columns of the contact sheet (default: about square)")
    look.add_argument("--exposure", type=_finite, default=0.0, metavar="EV", help="stops up (+) or down (-) (default 0)")
    look.add_argument("--view", choices=("srgb", "filmic"), default="srgb",
                      help="view transform: srgb (clip, sRGB curve; default) or filmic (ACES-like roll-off, then sRGB)")
    look.add_argument("--layer", choices=("beauty", "noisy", "albedo", "N", "depth", "crack"), default="beauty",
                      help="which layer to show (default: the beauty)")
    look.add_argument("--frames", type=_frames, metavar="A-B", help="only these frames of a folder")
    look.add_argument("--fps", type=_positive, metavar="F", help="movie frame rate (default: the frames' fps header)")
    look.add_argument("--json", action="store_true", help="one JSON line instead of the summary")
    look.add_argument("-q", "--quiet", action="store_true", help="no progress lines (errors and warnings still)")
    look.set_defaults(run=command_preview)

    wedge = commands.add_parser("wedge", help="render a scene once per combination of field values, with a contact sheet",
                                description="Look development: --set FIELD=V1,V2,... (repeatable; dotted scene paths, "
                                            "e.g. objects.vase.material.ior=1.4,1.5,1.6 or objects.vase.cracks.0.seed=1,2,3) "
                                            "and --link FIELD,FIELD=V1,V2,... (fields varied together) render every "
                                            "combination into its own folder and write DIR/wedge.png.")
    wedge.add_argument("scene", metavar="SCENE")
    wedge.add_argument("--set", action="append", metavar="FIELD=V1,V2,...",
                       help="a field and its values (repeatable: every combination is rendered)")
    wedge.add_argument("--link", action="append", metavar="FIELD,FIELD=V1,V2,...",
                       help="fields that take each value together (e.g. a material's ior and its crack material's); "
                            "repeatable, combined with every --set")
    wedge.add_argument("--frames", type=_frames, metavar="A-B", help="frames to render (default: the scene's last, "
                       "where its cracks have grown)")
    wedge.add_argument("--spp", type=_positive_int, metavar="N")
    wedge.add_argument("--resolution", type=_resolution, metavar="WxH")
    wedge.add_argument("--out", metavar="DIR", help="output folder (default: renders/<scene>-wedge/)")
    wedge.add_argument("--variant", choices=("auto", "cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb"))
    wedge.add_argument("--atlas", metavar="DIR")
    _cache_options(wedge)
    wedge.add_argument("--force", action="store_true", help="re-render frames that are already up to date")
    wedge.add_argument("--json", action="store_true", help="one JSON line instead of the summary")
    wedge.add_argument("-q", "--quiet", action="store_true", help="no progress lines (errors and warnings still)")
    wedge.set_defaults(run=command_wedge)

    render = commands.add_parser("render", help="render a scene to an EXR sequence (renders/<scene>/<scene>.<frame>.exr)")
    render.add_argument("scene", metavar="SCENE")
    render.add_argument("--frames", type=_frames, metavar="A-B", help="frames to render (default: the scene's)")
    render.add_argument("--spp", type=_positive_int, metavar="N")
    render.add_argument("--resolution", type=_resolution, metavar="WxH")
    render.add_argument("--out", metavar="DIR", help="output folder (default: renders/<scene>/)")
    render.add_argument("--variant", choices=("auto", "cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb"))
    render.add_argument("--denoise", action=argparse.BooleanOptionalAction, default=None,
                        help="denoise with Open Image Denoise, keeping the raw image in the noisy layer "
                             "(default: the scene's render.denoise)")
    render.add_argument("--atlas", metavar="DIR")
    _cache_options(render)
    render.add_argument("--force", action="store_true", help="re-render frames that are already up to date")
    render.add_argument("--json", action="store_true", help="print one JSON line at the end instead of the summary")
    render.add_argument("--workers", type=_positive_int, metavar="N",
                        help="render on a local Dask cluster of N worker processes")
    render.add_argument("--scheduler", metavar="ADDRESS", help="render on a running Dask cluster (tcp://host:8786)")
    render.add_argument("-q", "--quiet", action="store_true", help="no progress lines (errors and warnings still)")
    render.set_defaults(run=command_render)

    cache = commands.add_parser("cache", help="the stage cache: info, prune, clear",
                                description="Every stage's results are cached on disk by content key.")
    cache_commands = cache.add_subparsers(dest="cache_command", metavar="ACTION", required=True)
    info = cache_commands.add_parser("info", help="entries and bytes per stage, hits and misses of the last run")
    info.add_argument("--json", action="store_true")
    info.set_defaults(run=command_cache_info)
    prune = cache_commands.add_parser("prune", help="remove least recently used entries down to a size")
    prune.add_argument("--max-size", required=True, metavar="SIZE", help="e.g. 500M, 2G")
    prune.set_defaults(run=command_cache_prune)
    clear = cache_commands.add_parser("clear", help="remove every entry")
    clear.set_defaults(run=command_cache_clear)
    for action in (info, prune, clear):
        _cache_options(action, can_turn_off=False)
    return parser


VECTOR_OPTIONS = ("--at", "--ray", "--toward")


def _join_negative_vectors(argv: Sequence[str]) -> list[str]:
    """``--at -1,2,3`` as ``--at=-1,2,3``: argparse would take ``-1,2,3`` for an option."""
    joined: list[str] = []
    tokens = list(argv)
    k = 0
    while k < len(tokens):
        token = tokens[k]
        following = tokens[k + 1] if k + 1 < len(tokens) else ""
        if token in VECTOR_OPTIONS and following[:1] == "-" and following[1:2].replace(".", "0").isdigit():
            joined.append(f"{token}={following}")
            k += 2
            continue
        joined.append(token)
        k += 1
    return joined


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    arguments = parser.parse_args(_join_negative_vectors(sys.argv[1:] if argv is None else argv))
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
