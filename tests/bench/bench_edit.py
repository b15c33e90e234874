"""Benchmark: how fast ``crackle edit`` answers a change (issue 35, section 3). Prints JSON.

    .venv/bin/python tests/bench/bench_edit.py [--templates stone/branching,glass/star] [--no-preview]

The bunny (tests/data/bunny00.off, 75,408 triangles) with one crack of each atlas template (the pan
glass's 6,670-node star is left out unless named: it is a pane's template, not an object's), in an
:class:`~pipeline.edit.session.EditSession` on a fresh stage cache, as the editor runs it. Per template,
each kind of change is applied and timed to the carving volume (what the page shows first) and to
the carved mesh: ``depth``, ``width``, ``material`` (the object's roughness), ``anchor`` (a new ray),
``scale``, ``seed`` (templates with a recipe), ``duration`` (timing only), and ``timeline``: one frame on before the editor
has carved the other frames in the background (``timeline_uncached``), and one more after it has
(``timeline``, what a scrub costs once the page has been idle for ``prefetch_seconds``). Then the first
preview at 480x270 (4 spp, denoised), from a process that has rendered nothing yet.

Goals (issue 35): depth, width, material within 0.5 s to the mesh; anchor, scale, seed within
1.0 s; timeline within 0.2 s; the carving volume within half of those; the first preview within 3 s.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
sys.path.insert(0, str(REPO))

from pipeline.crack.atlas import Atlas  # noqa: E402
from pipeline.edit.session import EditSession, preview_picture  # noqa: E402
from pipeline.errors import CrackleError  # noqa: E402
from pipeline.stages.cache import StageCache  # noqa: E402

GOALS = {"depth": 0.5, "width": 0.5, "material": 0.5, "anchor": 1.0, "scale": 1.0, "seed": 1.0, "timeline": 0.2}

SCENE = """# The bunny with one crack, for bench_edit.py.
version = 1
name = "bench_edit"
seed = 1

[render]
resolution = [480, 270]
spp = 4
denoise = true
frames = [0, 12]
fps = 12

[camera]
fov = 35.0
keys = [{{ time = 0.0, origin = [0.0, -2.6, 1.3], target = [0.0, 0.0, 0.0], up = [0.0, 0.0, 1.0] }}]

[environment]
radiance = [0.6, 0.6, 0.65]

[[objects]]
name = "bunny"
mesh = "{mesh}"
material = {{ type = "stone", color = [0.6, 0.55, 0.5], roughness = 0.5 }}

[[objects.cracks]]
template = "{template}"
ray = [0.0, -2.0, 1.0, 0.0, 1.0, -0.5]
toward = [0.0, 0.0, 1.0]
scale = 0.25
start_time = -0.2
duration = 0.8
"""


def timed(session: EditSession, frame: int, change) -> dict[str, float]:
    started = time.perf_counter()
    problems = change()
    if problems:
        raise CrackleError(list(problems))
    snapshot = session.snapshot
    session.carving_views(snapshot, frame)
    volume = time.perf_counter() - started
    session.objects_at(snapshot, frame)
    return {"volume": round(volume, 3), "mesh": round(time.perf_counter() - started, 3)}


def bench_template(folder: Path, template: str, atlas: Atlas) -> dict:
    scene = folder / f"{template.replace('/', '_')}.toml"
    scene.write_text(SCENE.format(mesh=str(REPO / "tests" / "data" / "bunny00.off"), template=template))
    session = EditSession(scene, atlas, StageCache(folder / "cache"))
    frame = 6
    start = time.perf_counter()
    session.objects_at(session.snapshot, frame)
    row: dict = {"template": template, "open": round(time.perf_counter() - start, 3)}
    changes = {
        "depth": lambda: session.change_crack(0, 0, "depth", 0.012),
        "width": lambda: session.change_crack(0, 0, "width", 0.01),
        "material": lambda: session.change(("objects", 0, "material", "roughness"), 0.3),
        "anchor": lambda: session.change_crack(0, 0, "ray", [0.2, -2.0, 1.0, -0.1, 1.0, -0.5]),
        "scale": lambda: session.change_crack(0, 0, "scale", 0.22),
        "seed": lambda: session.change_crack(0, 0, "seed", 7),
        # Not in the table: timing moves nothing on the surface, so the sweep is reused.
        "duration": lambda: session.change_crack(0, 0, "duration", 1.1),
    }
    for kind, change in changes.items():
        try:
            row[kind] = timed(session, frame, change)
        except CrackleError as error:
            row[kind] = {"error": error.problems[0][-160:]}
    row["timeline_uncached"] = timed(session, frame + 1, lambda: ())
    # The editor carves the other frames while nothing else is asked for: a step then reads one.
    started = time.perf_counter()
    row["prefetched_frames"] = session.prefetch(session.snapshot, frame + 1)
    row["prefetch_seconds"] = round(time.perf_counter() - started, 3)
    row["timeline"] = timed(session, frame + 2, lambda: ())
    row["met"] = {
        kind: (row[kind].get("mesh", 1e9) <= goal and row[kind].get("volume", 1e9) <= goal / 2)
        for kind, goal in GOALS.items()
        if isinstance(row.get(kind), dict)
    }
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--templates", help="comma-separated template keys (default: every one but glass/pan)")
    parser.add_argument("--no-preview", action="store_true")
    arguments = parser.parse_args()
    atlas = Atlas.default()
    templates = arguments.templates.split(",") if arguments.templates else [k for k in atlas.keys() if k != "glass/pan"]
    folder = Path(tempfile.mkdtemp(prefix="crackle-bench-edit-"))
    try:
        rows = [bench_template(folder, key, atlas) for key in templates]
        result: dict = {"benchmark": "edit", "mesh": "bunny00.off (75,408 triangles)", "goals_seconds": GOALS, "rows": rows}
        if not arguments.no_preview:
            from pipeline.render.variants import choose_variant

            session = EditSession(folder / f"{templates[0].replace('/', '_')}.toml", atlas, StageCache(folder / "cache"))
            session.objects_at(session.snapshot, 6)  # geometry cached: the preview's own cost
            picture = preview_picture(session, session.snapshot, 6, choose_variant("auto"), (480, 270), 4)
            result["first_preview_seconds"] = round(picture.seconds, 3)
            second = preview_picture(session, session.snapshot, 6, choose_variant("auto"), (480, 270), 4)
            result["next_preview_seconds"] = round(second.seconds, 3)
        print(json.dumps(result))
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
