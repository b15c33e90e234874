"""Benchmarks of cracking objects (paper, Section 3). Prints one JSON object per benchmark.

    .venv/bin/python tests/bench/bench_carve.py [issue9] [opened] [bunny] [pane] [mesh-size] [pattern-size]

``issue9`` also times Blender's Boolean solvers when ``CRACKLE_BPY_PYTHON`` names a Python with
``bpy==5.0.1`` installed (its own venv; bpy is never a crackle dependency), and says so when not.

``opened`` is a survey, not a timing: every atlas template but glass/pan at the top of a flat
slab, a sphere (r = 0.5, 20,480 triangles: issue 9's) and the bunny, with and without the
carrier, each with the share of its length where the crack breaks the surface
(``CrackResult.opened_share``) and the older rim measure (crack rim over twice the skeleton's
length, which junction corners and tips keep below 1 even on the flat slab).

Not unit tests: timings on a shared machine are noisy, so each benchmark reports ratios
measured within one run (our stages against the Boolean, the Boolean against a reference
subtraction) next to the absolute seconds.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import manifold3d
import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_synthesis import PANE_RECIPE  # noqa: E402

from pipeline.crack.pattern import Arc, CrackPattern  # noqa: E402
from pipeline.crack.synthesis import synthesize  # noqa: E402
from pipeline.crack.template import CrackTemplate, NodeProfiles  # noqa: E402
from pipeline.geometry.carve import object_solid  # noqa: E402
from pipeline.geometry.mesh_files import load_mesh  # noqa: E402
from pipeline.geometry.skeleton import anchor_at, anchor_by_ray, map_pattern  # noqa: E402
from pipeline.geometry.surface import SurfaceMesh  # noqa: E402
from pipeline.geometry.sweep.building import build_chains  # noqa: E402
from pipeline.geometry.sweep.chain import Chain  # noqa: E402
from pipeline.geometry.sweep.tubes import chain_tube  # noqa: E402
from pipeline.geometry.weld import WELD_TOLERANCE  # noqa: E402
from pipeline.stages.cracking import crack_mesh  # noqa: E402

DATA = HERE.parent / "data"


def stone_template(segment_length: float = 0.02, seed: int = 3) -> CrackTemplate:
    return synthesize(
        {
            "name": "bench",
            "material": "stone",
            "seed": seed,
            "generator": "branching",
            "parameters": {"branch_count": 4, "generations": 3, "branch_probability": 0.12, "segment_length": segment_length},
        }
    )


def top_anchor(mesh: SurfaceMesh):
    return anchor_by_ray(mesh, mesh.vertices.mean(axis=0) + [0, 0, 10 * mesh.scale], [0, 0, -1.0])


def densify(chain: Chain, count: int) -> Chain:
    """The chain resampled to ``count`` vertices by linear interpolation along its index."""
    old = np.arange(len(chain.points))
    new = np.linspace(0, len(chain.points) - 1, count)

    def along(values: np.ndarray) -> np.ndarray:
        flat = values.reshape(len(values), -1)
        return np.stack([np.interp(new, old, flat[:, j]) for j in range(flat.shape[1])], axis=1).reshape(
            (count,) + values.shape[1:]
        )

    normals = along(chain.normals)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    directions = along(chain.directions)
    directions -= np.einsum("ij,ij->i", directions, normals)[:, None] * normals
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return Chain(along(chain.points), normals, directions, along(chain.sections))


def _subtract_one_tube(
    mesh: SurfaceMesh, pattern: CrackPattern, template: CrackTemplate, scale: float, triangles: int
) -> tuple[float, int, float]:
    """Map a single-chain ``pattern`` with the template's root profile, sweep it into one tube of
    about ``triangles`` triangles, and time manifold3d subtracting it from ``mesh``.

    Returns: seconds, the tube's triangle count, the chain's length on the surface.
    """
    profile = template.profiles[0].curves[0]
    single = CrackTemplate(
        "reference", "stone", pattern, tuple(NodeProfiles.uniform(pattern.ways(n), profile) for n in range(pattern.node_count))
    )
    skeleton = map_pattern(mesh, pattern, top_anchor(mesh), np.array([1.0, 0.0, 0.0]), scale)
    chain = build_chains(skeleton, single, scale)[0]
    ring = chain.sections.shape[1]
    vertices, faces = chain_tube(densify(chain, max(2, triangles // (2 * ring))))
    cutter = manifold3d.Manifold(manifold3d.Mesh64(np.array(vertices, order="C"), np.array(faces, dtype=np.uint64, order="C")))
    base = object_solid(mesh)
    started = time.perf_counter()
    manifold3d.Manifold.batch_boolean([base, cutter], manifold3d.OpType.Subtract).to_mesh64()
    return time.perf_counter() - started, len(faces), float(sum(arc.length for arc in skeleton.arcs))


def single_tube_reference(mesh: SurfaceMesh, template: CrackTemplate, scale: float, triangles: int) -> tuple[float, int]:
    """One straight tube (a single arc of two pattern units) of about ``triangles`` triangles."""
    seconds, count, _ = _subtract_one_tube(mesh, CrackPattern(2, (Arc(0, 1, 2.0, 0.0),)), template, scale, triangles)
    return seconds, count


def spiral_tube_reference(
    mesh: SurfaceMesh, template: CrackTemplate, scale: float, length: float, triangles: int
) -> tuple[float, int, float]:
    """One spiral tube as long as the whole crack (pattern units ``length``) and of about
    ``triangles`` triangles: the same amount of surface cut, by a single operand."""
    from pipeline.crack.pattern import LayoutGraph

    spacing = 4.0 * template.max_radius()  # turns far enough apart not to touch
    b = spacing / (2 * np.pi)
    theta_end = np.sqrt(2 * length / b)  # arc length of r = b θ is about b θ² / 2
    theta = np.sqrt(np.linspace(0.0, theta_end**2, 4000))[1:] + 2 * np.pi
    points = np.column_stack([b * theta * np.cos(theta), b * theta * np.sin(theta)])
    layout = LayoutGraph(points - points[0], np.column_stack([np.arange(len(points) - 1), np.arange(1, len(points))]))
    return _subtract_one_tube(mesh, CrackPattern.from_layout(layout), template, scale, triangles)


def stage_times(mesh: SurfaceMesh, template: CrackTemplate, scale: float, repeats: int = 3) -> dict[str, float]:
    """Median seconds per stage over ``repeats`` runs."""
    runs = [crack_mesh(mesh, template, top_anchor(mesh), np.array([1.0, 0.0, 0.0]), scale) for _ in range(repeats)]
    return {stage: float(np.median([r.seconds[stage] for r in runs])) for stage in runs[0].seconds} | {
        "cutter_triangles": runs[0].volume.triangle_count,
        "triangles_out": runs[0].cracked.triangle_count,
        "skeleton_vertices": runs[0].skeleton.vertex_count,
    }


def bench_bunny() -> dict:
    mesh = load_mesh(DATA / "bunny00.off").mesh
    template = stone_template()
    scale = 0.25 * mesh.scale
    times = stage_times(mesh, template, scale)
    reference, reference_triangles = single_tube_reference(mesh, template, scale, times["cutter_triangles"])
    crack_length = sum(a.length for a in template.pattern.arcs)
    spiral, spiral_triangles, spiral_length = spiral_tube_reference(
        mesh, template, scale, crack_length, times["cutter_triangles"]
    )
    ours = times["map"] + times["sweep"]
    return {
        "benchmark": "bunny-stone",
        "triangles_in": len(mesh.faces),
        "pattern_nodes": template.pattern.node_count,
        **times,
        "crack_length": crack_length * scale,
        "single_tube_boolean": reference,
        "single_tube_triangles": reference_triangles,
        "spiral_tube_boolean": spiral,
        "spiral_tube_triangles": spiral_triangles,
        "spiral_tube_length": spiral_length,
        "ours_over_boolean": ours / times["boolean"],
        "boolean_over_single_tube": times["boolean"] / reference,
        "boolean_over_spiral_tube": times["boolean"] / spiral,
    }


def bench_pane() -> dict:
    box = trimesh.creation.box(extents=(1.0, 1.0, 0.02))
    mesh = SurfaceMesh(box.vertices, box.faces)
    template = synthesize(PANE_RECIPE)
    started = time.perf_counter()
    result = crack_mesh(mesh, template, anchor_at(mesh, [0.02, -0.01, 0.01]), np.array([1.0, 0.0, 0.0]), 0.45)
    total = time.perf_counter() - started
    return {
        "benchmark": "pane-glass",
        "triangles_in": len(mesh.faces),
        "pattern_nodes": template.pattern.node_count,
        "triangles_out": result.cracked.triangle_count,
        "watertight": result.cracked.is_watertight(),
        "seconds": {k: round(v, 3) for k, v in result.seconds.items()},
        "total_with_setup": round(total, 3),
    }


def bench_mesh_size() -> dict:
    template = stone_template()
    rows = []
    for subdivisions in (4, 5, 6, 7):
        ball = trimesh.creation.icosphere(subdivisions=subdivisions)
        mesh = SurfaceMesh(ball.vertices, ball.faces)
        times = stage_times(mesh, template, 0.5, repeats=1)
        rows.append(
            {"triangles_in": len(mesh.faces), **{k: round(v, 3) if isinstance(v, float) else v for k, v in times.items()}}
        )
    return {"benchmark": "mesh-size", "pattern_nodes": template.pattern.node_count, "rows": rows}


def bench_pattern_size() -> dict:
    mesh = load_mesh(DATA / "bunny00.off").mesh
    rows = []
    for segment_length, smoothing in ((0.12, 0), (0.04, 0), (0.02, 1), (0.01, 1)):
        recipe = {
            "name": "bench",
            "material": "stone",
            "seed": 3,
            "generator": "branching",
            "parameters": {"branch_count": 4, "generations": 3, "branch_probability": 0.12, "segment_length": segment_length},
            "steps": [{"op": "smooth", "iterations": smoothing}] if smoothing else [],
        }
        template = synthesize(recipe)
        times = stage_times(mesh, template, 0.25 * mesh.scale, repeats=1)
        rows.append(
            {
                "pattern_nodes": template.pattern.node_count,
                **{k: round(v, 3) if isinstance(v, float) else v for k, v in times.items()},
            }
        )
    pane = synthesize(PANE_RECIPE)
    times = stage_times(mesh, pane, 0.25 * mesh.scale, repeats=1)
    rows.append(
        {
            "pattern_nodes": pane.pattern.node_count,
            "template": "glass pane star",
            **{k: round(v, 3) if isinstance(v, float) else v for k, v in times.items()},
        }
    )
    return {"benchmark": "pattern-size", "triangles_in": len(mesh.faces), "rows": rows}


BLENDER_SCRIPT = r"""
import sys, time, bpy, bmesh
object_path, cutter_path, solver = sys.argv[-3:]
bpy.ops.wm.read_factory_settings(use_empty=True)
def load(path):
    import numpy as np
    data = np.load(path)
    mesh = bpy.data.meshes.new(path)
    mesh.from_pydata(data["vertices"].tolist(), [], data["faces"].tolist())
    thing = bpy.data.objects.new(path, mesh)
    bpy.context.scene.collection.objects.link(thing)
    return thing
target, cutter = load(object_path), load(cutter_path)
if solver == "MANIFOLD":
    # Blender's Manifold solver wants each operand a manifold: the cutter's loose parts apart.
    bpy.context.view_layer.objects.active = cutter
    cutter.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.mesh.separate(type="LOOSE")
    bpy.ops.object.mode_set(mode="OBJECT")
    parts = bpy.data.collections.new("cutter")
    for thing in list(bpy.context.selected_objects):
        for home in list(thing.users_collection):
            home.objects.unlink(thing)
        parts.objects.link(thing)
started = time.perf_counter()
modifier = target.modifiers.new("carve", "BOOLEAN")
modifier.operation, modifier.solver = "DIFFERENCE", solver
if solver == "MANIFOLD":
    modifier.operand_type, modifier.collection = "COLLECTION", parts
else:
    modifier.object = cutter
depsgraph = bpy.context.evaluated_depsgraph_get()
evaluated = target.evaluated_get(depsgraph)
result = evaluated.to_mesh()
seconds = time.perf_counter() - started
print("BLENDER", solver, seconds, len(result.polygons))
"""


def blender_seconds(mesh: SurfaceMesh, vertices: np.ndarray, faces: np.ndarray) -> dict[str, object]:
    """Blender's Boolean modifier on the same object and cutter, in the separate interpreter named
    by ``$CRACKLE_BPY_PYTHON`` (a venv with ``bpy==5.0.1``, never a crackle dependency)."""
    import os
    import subprocess
    import tempfile

    python = os.environ.get("CRACKLE_BPY_PYTHON")
    if not python or not Path(python).exists():
        return {
            "blender": ("absent: set CRACKLE_BPY_PYTHON to a Python with bpy==5.0.1 (pip install bpy==5.0.1 in its own venv)")
        }
    results: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as folder:
        np.savez(Path(folder) / "object.npz", vertices=mesh.vertices, faces=mesh.faces)
        np.savez(Path(folder) / "cutter.npz", vertices=vertices, faces=faces)
        script = Path(folder) / "carve.py"
        script.write_text(BLENDER_SCRIPT)
        for solver in ("MANIFOLD", "FLOAT", "EXACT"):
            run = subprocess.run(
                [python, str(script), str(Path(folder) / "object.npz"), str(Path(folder) / "cutter.npz"), solver],
                capture_output=True,
                text=True,
                timeout=600,
            )
            line = next((text for text in run.stdout.splitlines() if text.startswith("BLENDER")), None)
            results[f"blender_{solver.lower()}"] = float(line.split()[2]) if line else f"failed: {run.stderr[-300:]}"
    return results


def bench_issue9() -> dict:
    """Issue 9's goals on the bunny, for stone/branching and glass/star from the atlas: the whole
    carve in process (read the mesh, map, sweep, subtract) against the bare manifold3d
    subtraction of its own carving volume, and the Boolean against one tube of equal triangles."""
    from pipeline.crack.atlas import Atlas
    from pipeline.geometry.skeleton import anchor_at as anchor

    rows = []
    atlas = Atlas(HERE.parent.parent / "atlas")
    for key in ("stone/branching", "glass/star"):
        template = atlas.load(key)
        best: dict[str, float] = {}
        for _ in range(3):  # the fastest of three: the least disturbed by the machine
            started = time.perf_counter()
            mesh = load_mesh(DATA / "bunny00.off").mesh
            loaded = time.perf_counter()
            top = mesh.vertices[np.argmax(mesh.vertices[:, 2])]
            result = crack_mesh(mesh, template, anchor(mesh, top), np.array([1.0, 0.2, 0.1]), 0.25 * mesh.scale)
            total = time.perf_counter() - started
            vertices, faces = result.volume_mesh()
            bare_start = time.perf_counter()
            base = manifold3d.Manifold(
                manifold3d.Mesh64(np.array(mesh.vertices, order="C"), np.array(mesh.faces, dtype=np.uint64, order="C"))
            )
            cutter = manifold3d.Manifold(
                manifold3d.Mesh64(np.array(vertices, order="C"), np.array(faces, dtype=np.uint64, order="C"))
            )
            built = time.perf_counter()
            (base - cutter).to_mesh64()
            bare = time.perf_counter() - bare_start
            # The subtraction alone, both solids freshly built before the clock starts: what the
            # one-tube floor times.
            base = object_solid(mesh)
            cutter = manifold3d.Manifold(
                manifold3d.Mesh64(np.array(vertices, order="C"), np.array(faces, dtype=np.uint64, order="C"))
            )
            alone_start = time.perf_counter()
            manifold3d.Manifold.batch_boolean([base, cutter], manifold3d.OpType.Subtract).to_mesh64()
            alone = time.perf_counter() - alone_start
            # The floor of any carve that subtracts from the whole object's solid and makes the
            # result weld-safe with manifold's simplify, as ours does: the object's solid, the
            # cutter's, the subtraction and the simplify, with every stage of ours (read, map,
            # sweep, weld) at no cost.
            floor_start = time.perf_counter()
            base = object_solid(mesh)
            cutter = manifold3d.Manifold(
                manifold3d.Mesh64(np.array(vertices, order="C"), np.array(faces, dtype=np.uint64, order="C"))
            )
            (base - cutter).simplify(WELD_TOLERANCE * mesh.scale).to_mesh64()
            engine_floor = time.perf_counter() - floor_start
            run = {
                "load": loaded - started,
                **result.seconds,
                "whole_carve": total,
                "bare_subtraction": bare,
                "building_solids": built - bare_start,
                "subtraction_only": alone,
                "whole_object_floor": engine_floor,
            }
            best = run if not best or run["whole_carve"] < best["whole_carve"] else best
        floor, floor_triangles = single_tube_reference(mesh, template, 0.25 * mesh.scale, len(faces))
        row = {
            "template": key,
            "cutter_triangles": len(faces),
            **{k: round(v, 4) for k, v in best.items()},
            "one_tube_floor": round(floor, 4),
            "one_tube_triangles": floor_triangles,
            "boolean_over_one_tube": round(best["boolean"] / floor, 3),
            # Like with like: the floor's operands are built before its clock starts.
            "subtraction_over_one_tube": round(best["subtraction_only"] / floor, 3),
            "whole_over_bare": round(best["whole_carve"] / best["bare_subtraction"], 3),
            "whole_object_floor_over_bare": round(best["whole_object_floor"] / best["bare_subtraction"], 3),
        }
        blender = blender_seconds(mesh, vertices, faces)
        row.update(blender)
        if isinstance(blender.get("blender_manifold"), float):
            row["whole_over_blender_manifold"] = round(best["whole_carve"] / blender["blender_manifold"], 3)
            row["whole_object_floor_over_blender_manifold"] = round(best["whole_object_floor"] / blender["blender_manifold"], 3)
        rows.append(row)
    return {"benchmark": "issue9-bunny", "rows": rows}


def bench_opened() -> dict:
    from pipeline.crack.atlas import Atlas, crack_template
    from pipeline.stages.cracking import DEFAULT_SCALE

    atlas = Atlas(HERE.parent.parent / "atlas")
    ball = trimesh.creation.icosphere(subdivisions=5, radius=0.5)
    sphere = SurfaceMesh(ball.vertices, ball.faces)
    slab = trimesh.creation.box(extents=(8.0, 8.0, 1.0))
    meshes = {"flat": SurfaceMesh(slab.vertices, slab.faces), "sphere": sphere, "bunny": load_mesh(DATA / "bunny00.off").mesh}
    rows = []
    for name, mesh in meshes.items():
        # The slab carries the sphere's crack size, so the two differ only by the curvature.
        scale = DEFAULT_SCALE * (sphere.scale if name == "flat" else mesh.scale)
        top = np.array([0.1, 0.05, 0.5]) if name == "flat" else mesh.vertices[np.argmax(mesh.vertices[:, 2])]
        for key in atlas.keys():
            if key == "glass/pan":
                continue
            template = crack_template(atlas, key, None, None)
            for carrier in (False,) if name == "flat" else (False, True):
                result = crack_mesh(mesh, template, anchor_at(mesh, top), np.array([1.0, 0.2, 0.1]), scale, carrier=carrier)
                length = sum(arc.length for arc in result.skeleton.arcs)
                rows.append(
                    {
                        "mesh": name,
                        "template": key,
                        "carrier": carrier,
                        "opened": round(result.opened_share(sphere.scale / 2000 if name == "flat" else None), 4),
                        "rim": round(result.cracked.rim_length() / (2 * length), 4),
                    }
                )
                print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    lowest = {}
    for row in rows:
        group = f"{row['mesh']}{' carrier' if row['carrier'] else ''}"
        lowest[group] = min(lowest.get(group, 1.0), row["opened"])
    return {"benchmark": "opened", "rows": rows, "lowest_opened": lowest}


BENCHMARKS = {
    "issue9": bench_issue9,
    "opened": bench_opened,
    "bunny": bench_bunny,
    "pane": bench_pane,
    "mesh-size": bench_mesh_size,
    "pattern-size": bench_pattern_size,
}


def main(names: list[str]) -> None:
    for name in names or list(BENCHMARKS):
        print(json.dumps(BENCHMARKS[name]()), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
