"""``crackle grow``: one cracked mesh per frame of a growing crack."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from pipeline.cli.options import (
    anchor_options,
    atlas_option,
    crack_options,
    crack_spec,
    frame_range,
    options_named,
    positive,
    quiet_option,
)
from pipeline.cli.output import atlas_of, check_writable_folder, progress_for
from pipeline.errors import CrackleError


def command_grow(arguments: argparse.Namespace) -> int:
    from pipeline.geometry.mesh_files import load_mesh, write_mesh
    from pipeline.stages.cracking import grown_frames, prepare_crack

    started = time.perf_counter()
    out_dir = Path(arguments.output)
    if out_dir.exists() and not out_dir.is_dir():
        raise CrackleError(f"-o {out_dir}: exists and is not a folder; give a folder for the frames")
    check_writable_folder(out_dir, "-o")
    loaded = load_mesh(Path(arguments.mesh), repair=arguments.repair)
    mesh = loaded.mesh
    if loaded.flipped:
        print(f"crackle: {arguments.mesh}: the mesh was inside out; it has been turned the right way", file=sys.stderr)
    if loaded.repair_notice:
        print(f"crackle: {arguments.mesh}: {loaded.repair_notice}", file=sys.stderr)
    with options_named(arguments.mesh):
        crack = prepare_crack(mesh, crack_spec(arguments, grows=True), atlas_of(arguments))
    timing = crack.timing
    prepared = time.perf_counter()
    first, last = arguments.frames
    frames = list(range(first, last + 1))
    times = [frame / arguments.fps for frame in frames]
    stem = Path(arguments.mesh).stem
    progress = progress_for(arguments)
    written: list[Path] = []
    per_frame: list[float] = []
    for number, frame in zip(frames, grown_frames(mesh, crack, times)):
        path = write_mesh(out_dir / f"{stem}.{number:04d}.ply", frame.cracked.vertices, frame.cracked.faces, frame.cracked.crack)
        written.append(path)
        per_frame.append(frame.seconds["total"])
        progress(len(written), len(frames), f"frame {number} t={frame.time:.3f}s {frame.cracked.triangle_count} triangles")
    total = time.perf_counter() - started
    if arguments.json:
        print(
            json.dumps(
                {
                    "command": "grow",
                    "output": str(out_dir),
                    "frames": {"written": len(written)},
                    "crack": {"start": round(float(timing.start[0]), 6), "end": round(float(timing.end_time), 6)},
                    "seconds": {
                        "prepare": round(prepared - started, 4),
                        "frames": round(float(np.sum(per_frame)), 4),
                        "total": round(total, 4),
                    },
                }
            )
        )
        return 0
    print(
        f"wrote {len(written)} frames to {out_dir}/ ({written[0].name} .. {written[-1].name}); "
        f"crack from t={timing.start[0]:.3f}s to t={timing.end_time:.3f}s; "
        f"{np.mean(per_frame):.3f} s per frame, {total:.1f} s in all"
    )
    return 0


def register(commands: argparse._SubParsersAction) -> None:
    grow = commands.add_parser(
        "grow",
        help="animate a growing crack: one cracked mesh per frame",
        description="Map a template once, then write the object cracked as the crack has grown at each "
        "frame: DIR/<mesh>.<frame:04d>.ply.",
    )
    grow.add_argument("mesh", metavar="MESH", help="closed triangle mesh (.off .ply .obj .stl .glb)")
    anchor_options(grow, required=True)
    grow.add_argument("--frames", type=frame_range, required=True, metavar="A-B", help="frame range, inclusive")
    grow.add_argument("--fps", type=positive, required=True, metavar="F", help="frames per second (frame n is at n / F s)")
    crack_options(grow)
    grow.add_argument("-o", "--output", required=True, metavar="DIR/", help="the folder for the frames' meshes")
    atlas_option(grow)
    grow.add_argument("--json", action="store_true", help="print one JSON line at the end instead of the summary")
    quiet_option(grow)
    grow.set_defaults(run=command_grow)
