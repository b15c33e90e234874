"""``crackle carve``: crack a mesh, or write the mesh a scene's frame rendered."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from pipeline.cli.options import (
    anchor_options,
    atlas_option,
    cache_options,
    crack_options,
    crack_spec,
    finite,
    frame_number,
    options_named,
)
from pipeline.cli.output import atlas_of, stage_cache
from pipeline.errors import CrackleError

#: Below this share of its length opened, ``carve --check-volume`` says the crack is buried.
OPENED_NOTICE = 0.95

#: Options that describe a crack: a scene's carve takes its cracks from the scene instead.
CRACK_OPTIONS = (
    "template",
    "at",
    "ray",
    "toward",
    "scale",
    "depth",
    "width",
    "seed",
    "speed",
    "duration",
    "growth_time",
    "start_time",
    "time",
    "volume_out",
    "skeleton_out",
)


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
        raise CrackleError(
            f"{arguments.mesh}: carving a mesh needs {', '.join(missing)} (or give a scene file, whose crack it is)"
        )
    output = check_output_path(Path(arguments.output))
    for extra in (arguments.volume_out, arguments.skeleton_out):
        if extra:
            check_output_path(Path(extra))
    spec = crack_spec(arguments, grows=arguments.time is not None)
    with options_named(arguments.mesh):
        result = crack_object(
            Path(arguments.mesh), spec, atlas=atlas_of(arguments), repair=arguments.repair, time_s=arguments.time
        )
    for line in result.notices:
        print(f"crackle: {line}", file=sys.stderr)
    write_mesh(output, result.cracked.vertices, result.cracked.faces, result.cracked.crack)
    pieces_written = None
    if arguments.pieces:
        from pipeline.geometry.pieces import face_pieces, pieces_of

        cracked = result.cracked
        pieces = pieces_of(cracked.vertices, cracked.faces, cracked.crack)
        pieces_written = write_pieces(
            Path(arguments.pieces),
            "",
            cracked.vertices,
            cracked.faces,
            cracked.crack,
            face_pieces(pieces, len(cracked.faces)),
            pieces,
        )
    if arguments.volume_out and len(result.volume.faces):
        # Exactly the mesh that was subtracted (one closed mesh, junction solids included).
        vertices, faces = result.volume_mesh()
        write_mesh(Path(arguments.volume_out), vertices, faces)
    if arguments.skeleton_out and result.skeleton.arcs:
        vertices, faces = result.skeleton_mesh()
        write_mesh(Path(arguments.skeleton_out), vertices, faces)
    summary = {"command": "carve", "output": str(output), **result.summary()}
    if pieces_written is not None:
        summary["pieces"] = pieces_written
    status = 0
    if arguments.check_volume:
        from pipeline.stages.cracking import check_carve

        carve_check = check_carve(result)
        summary.update(carve_check.summary)
        for line in carve_check.notices + carve_check.problems:
            print(f"crackle: {line}", file=sys.stderr)
        status = 1 if carve_check.problems else 0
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
    given += [
        f"--{name.replace('_', '-')}"
        for name in ("carrier", "repair", "no_resample", "no_impact", "check_volume")
        if getattr(arguments, name)
    ]
    if given:
        raise CrackleError(
            f"{scene_path}: {', '.join(given)}: a scene's carve takes its cracks from the scene; remove them (or edit the scene)"
        )
    output = check_output_path(Path(arguments.output))
    cache = stage_cache(arguments)
    atlas = atlas_of(arguments)
    scene = checked_scene(scene_path, atlas, cache)
    names = [spec.name for spec in scene.objects]
    if arguments.scene_object is None:
        raise CrackleError(f"{scene_path}: give --object NAME, one of {', '.join(names)}")
    if arguments.scene_object not in names:
        from pipeline.validation import did_you_mean

        raise CrackleError(
            f"{scene_path}: --object {arguments.scene_object!r}: no such object"
            f"{did_you_mean(arguments.scene_object, names)}; the scene has {', '.join(names)}"
        )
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
    pieces_written = None
    if arguments.pieces:
        labels, pieces = _frame_pieces(graph, index, frame, posed)
        pieces_written = write_pieces(Path(arguments.pieces), arguments.scene_object, vertices, faces, flags, labels, pieces)
    cache.record_run("carve", graph.cache.stats.as_dict())
    stats = graph.cache.stats.as_dict().get("frame_geometry", {})
    print(
        json.dumps(
            {
                "command": "carve",
                "scene": str(scene_path),
                "object": arguments.scene_object,
                "frame": frame,
                "time": scene.frame_time(frame),
                "output": str(output),
                "space": "object" if arguments.object_space else "world",
                "triangles": int(len(faces)),
                "crack_triangles": int(len(crack.faces)),
                "from_cache": bool(stats.get("hits", 0)) and not stats.get("misses", 0),
                **({"pieces": pieces_written} if pieces_written is not None else {}),
            }
        )
    )
    return 0


def _frame_pieces(graph, index: int, frame: int, posed) -> tuple[np.ndarray, tuple]:
    """Per-face piece ids of the frame's mesh (surface faces, then crack walls) and the pieces,
    named as every frame names them (:mod:`pipeline.geometry.pieces`)."""
    if posed.surface_pieces is not None:
        return np.concatenate([posed.surface_pieces, posed.crack_pieces]), posed.pieces
    from pipeline.stages.frames import carved_at, piece_state

    item = graph.prepared(index)
    state = piece_state(item, carved_at(item, graph.scene.frame_time(frame)))
    walls = state.cracked.crack  # the frame's surface faces, then its crack walls, each in the carve's order
    return np.concatenate([state.labels[~walls], state.labels[walls]]), state.pieces


def write_pieces(
    folder: Path, name: str, vertices: np.ndarray, faces: np.ndarray, crack: np.ndarray, labels: np.ndarray, pieces: tuple
) -> dict:
    """Each piece as ``<folder>/[<name>.]piece_<id>.ply`` (its faces, crack walls flagged) and the
    table of them as ``<folder>/[<name>.]pieces.json``; returns what was written."""
    import json as json_module

    from pipeline.atomic import write_atomically
    from pipeline.cli.output import check_writable_folder
    from pipeline.geometry.mesh_files import write_mesh

    check_writable_folder(folder, "--pieces")
    prefix = f"{name}." if name else ""
    files = []
    for piece in pieces:
        chosen = labels == piece.id
        used, inverse = np.unique(faces[chosen].ravel(), return_inverse=True)
        path = folder / f"{prefix}piece_{piece.id}.ply"
        write_mesh(path, vertices[used], inverse.reshape(-1, 3), crack[chosen])
        files.append(str(path))
    table = {"object": name or None, "pieces": [piece.summary() for piece in pieces]}
    listing = folder / f"{prefix}pieces.json"
    write_atomically(listing, json_module.dumps(table, indent=1) + "\n")
    return {"folder": str(folder), "count": len(pieces), "table": str(listing), "ids": [piece.id for piece in pieces]}


def register(commands: argparse._SubParsersAction) -> None:
    carve = commands.add_parser(
        "carve",
        help="crack a mesh: map a template onto it, sweep the carving volume, subtract it",
        description="Map an atlas template onto a closed mesh from an anchor and a direction, sweep its "
        "profiles into a carving volume and carve it out; or, given a scene, write the mesh one of its "
        "frames rendered. Prints one line of JSON.",
    )
    carve.add_argument(
        "mesh",
        metavar="MESH_OR_SCENE",
        help="closed triangle mesh (.off .ply .obj .stl .glb), or a "
        "scene (.toml) with --object and --frame: the mesh that frame rendered",
    )
    anchor_options(carve, required=False)
    crack_options(carve)
    carve.add_argument(
        "-o", "--output", required=True, metavar="OUT.ply|.obj|.glb", help="the cracked mesh (PLY flags the crack faces)"
    )
    carve.add_argument("--object", dest="scene_object", metavar="NAME", help="with a scene: the object to write")
    carve.add_argument("--frame", type=frame_number, metavar="N", help="with a scene: the frame (default: its last)")
    carve.add_argument(
        "--object-space",
        action="store_true",
        help="with a scene: write the mesh in the object's own space (default: world space, as rendered)",
    )
    carve.add_argument("--volume-out", metavar="FILE", help="also write the carving volume, exactly as subtracted")
    carve.add_argument(
        "--check-volume",
        action="store_true",
        help="check the carving volume for self-intersections and overlaps (exact triangle tests, "
        "independent of the Boolean engine); reported in the JSON line, exit 1 if any",
    )
    carve.add_argument("--skeleton-out", metavar="FILE", help="also write the skeleton (as thin ribbons)")
    carve.add_argument(
        "--pieces",
        metavar="DIR",
        help="also write each piece (connected component) as DIR/[<object>.]piece_<id>.ply and their ids, "
        "volumes, centroids and bounds as DIR/[<object>.]pieces.json",
    )
    carve.add_argument(
        "--json", action="store_true", help="the summary is always one JSON line; accepted for symmetry with render and grow"
    )
    carve.add_argument("--time", type=finite, metavar="T", help="carve the crack as grown at T seconds (F(T))")
    cache_options(carve)
    atlas_option(carve)
    carve.set_defaults(run=command_carve)
