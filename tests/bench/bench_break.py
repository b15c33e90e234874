"""Benchmark of breaking (issue 38): the shatter scene's pieces and their fall. Prints one JSON object.

    .venv/bin/python tests/bench/bench_break.py [scenes/shatter.toml] [--object pane]

Measured in one run, with an empty stage cache: the carve at the break and the pieces found there,
the simulation (seconds in all, MuJoCo's own of them, per simulated second and per frame; contacts; the deepest
penetration and its frame; energy at the break, its largest rise between frames, at rest), then
the seconds per frame of the geometry after the break (moving the pieces: no carve) against one
before it (a carve). Not a unit test: timings on a shared machine are noisy.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from pipeline.crack.atlas import Atlas  # noqa: E402
from pipeline.stages.cache import StageCache  # noqa: E402
from pipeline.stages.graph import SceneGraph, checked_scene  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scene", nargs="?", default=str(REPO / "scenes" / "shatter.toml"))
    parser.add_argument("--object", default="pane")
    arguments = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        atlas = Atlas.default()
        cache = StageCache(Path(folder))
        scene = checked_scene(Path(arguments.scene), atlas, cache)
        graph = SceneGraph(scene, atlas, cache)
        index = [spec.name for spec in scene.objects].index(arguments.object)
        breaking = scene.objects[index].breaking
        fps = scene.render.fps
        began = time.perf_counter()
        rest = graph.rest_frame(index)
        rest_seconds = time.perf_counter() - began
        began = time.perf_counter()
        motion = graph.simulation(index)
        simulation_seconds = time.perf_counter() - began
        simulation = motion.simulation
        simulated = float(simulation.times[-1])
        before = max(int(breaking.time * fps) - 2, 0)
        began = time.perf_counter()
        graph.object_at(index, before)
        before_seconds = time.perf_counter() - began
        after_frames = list(motion.frames[1:])
        began = time.perf_counter()
        for frame in after_frames:
            graph.object_at(index, frame)
        after_seconds = (time.perf_counter() - began) / max(len(after_frames), 1)
        energy = simulation.energy
        rises = np.diff(energy)
        worst = int(np.argmax(simulation.penetration))
        print(
            json.dumps(
                {
                    "benchmark": "break",
                    "scene": scene.name,
                    "object": arguments.object,
                    "break_time_s": breaking.time,
                    "pieces_at_break": len(rest.pieces),
                    "moving_pieces": len(motion.moving),
                    "pairs_left_not_colliding": len(simulation.excluded),
                    "substeps_per_frame": breaking.substeps,
                    "frames_simulated": len(simulation.times),
                    "simulated_seconds": round(simulated, 4),
                    "rest_frame_s": round(rest_seconds, 3),
                    "simulation_s": round(simulation_seconds, 3),
                    "mujoco_s": round(simulation.seconds, 3),
                    "simulation_s_per_simulated_s": round(simulation_seconds / max(simulated, 1e-9), 3),
                    "simulation_s_per_frame": round(simulation_seconds / len(simulation.times), 4),
                    "contacts_max": int(simulation.contacts.max()),
                    "contacts_at_rest": int(simulation.contacts[-1]),
                    "penetration_max_mm": round(1000 * float(simulation.penetration.max()), 3),
                    "penetration_worst_frame": int(motion.frames[worst]),
                    "penetration_after_rest_mm": round(1000 * float(simulation.penetration[-10:].max()), 4),
                    "energy_at_break_J": round(float(energy[0]), 5),
                    "energy_largest_rise_J": round(float(rises.max()), 6),
                    "energy_at_rest_J": round(float(energy[-1]), 5),
                    "speed_last_frames_max_m_s": round(
                        float((np.linalg.norm(np.diff(simulation.positions[-4:], axis=0), axis=2) * fps).max()), 6
                    ),
                    "geometry_s_per_frame_before_break": round(before_seconds, 3),
                    "geometry_s_per_frame_after_break": round(after_seconds, 4),
                }
            )
        )


if __name__ == "__main__":
    main()
