"""The stage graph and its disk cache (issue 11): content keys, what a change recomputes,
entries that are atomic, checksummed and pruned, frames that resume after a crash, chunks that
render side by side, and frames on a Dask cluster."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT, REPO

from pipeline.cli import main as crackle
from pipeline.crack.atlas import Atlas
from pipeline.scene.loader import load_scene
from pipeline.scene.model import SceneError
from pipeline.stages.cache import CacheError, StageCache, default_cache_root, parse_size
from pipeline.stages.farm import Farm, chunks_of, render_on_cluster
from pipeline.stages.graph import SceneGraph
from pipeline.stages.request import RenderRequest
from pipeline.stages.sequence import render_sequence

TINY = REPO / "tests" / "data" / "scenes" / "tiny_ice.toml"
FAKE = "fake_backend:FakeRenderer"
TESTS = Path(__file__).resolve().parent

MESH_SCENE = """
version = 1
name = "cubes"
[render]
resolution = [24, 16]
spp = 2
frames = [0, 2]
fps = 4
[camera]
fov = 40.0
keys = [{ time = 0.0, origin = [3.0, -4.0, 3.0], target = [0.0, 0.0, 0.0] }]
[[lights]]
type = "point"
position = [2.0, -2.0, 4.0]
intensity = 20.0
[[objects]]
name = "left"
mesh = "cube.off"
translate = [-1.2, 0.0, 0.0]
material = "stone"
[[objects.cracks]]
template = "stone/branching"
at = [-1.2, 0.0, 1.0]
toward = [1.0, 0.0, 0.0]
scale = 0.5
seed = SEED_LEFT
speed = 1.0
[[objects]]
name = "right"
primitive = "sphere"
size = [1.0]
translate = [1.2, 0.0, 0.0]
material = "clay"
[[objects.cracks]]
template = "clay/network"
at = [1.2, 0.0, 1.0]
toward = [1.0, 0.0, 0.0]
scale = 0.4
"""


def mesh_scene(folder: Path, seed_left: int = 3, fov: float = 40.0) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    if not (folder / "cube.off").exists():
        shutil.copy(REPO / "tests" / "data" / "cube.off", folder / "cube.off")
    path = folder / "cubes.toml"
    path.write_text(MESH_SCENE.replace("SEED_LEFT", str(seed_left)).replace("fov = 40.0", f"fov = {fov}"))
    return path


def graph_of(path: Path, cache: StageCache) -> SceneGraph:
    return SceneGraph(load_scene(path, Atlas(ATLAS_ROOT)), Atlas(ATLAS_ROOT), cache)


def geometry_misses(cache: StageCache) -> int:
    return sum(cache.stats.misses.get(stage, 0) for stage in ("mesh", "template", "mapping", "frame_geometry"))


# --- the cache itself ---------------------------------------------------------------------------


def test_an_entry_round_trips_and_the_first_writer_wins(tmp_path: Path) -> None:
    cache = StageCache(tmp_path)
    assert cache.get_or_compute("stage", "ab" * 32, lambda: {"value": np.arange(3)})["value"].tolist() == [0, 1, 2]
    assert cache.stats.misses == {"stage": 1}
    cache.write("stage", "ab" * 32, {"value": "second"})  # a slower process finishing the same entry
    again = StageCache(tmp_path)
    assert again.get_or_compute("stage", "ab" * 32, lambda: pytest.fail("recomputed"))["value"].tolist() == [0, 1, 2]
    assert again.stats.hits == {"stage": 1}
    assert not [p for p in tmp_path.rglob("*") if p.name.startswith(".crackle-tmp")]


@pytest.mark.parametrize("damage", ["truncate", "flip_a_byte", "empty", "not_a_pickle"])
def test_a_damaged_entry_is_recomputed_with_a_warning(tmp_path: Path, damage: str) -> None:
    import pickle

    from pipeline.stages import cache as cache_module

    warnings: list[str] = []
    cache = StageCache(tmp_path, warn=warnings.append)
    cache.get_or_compute("stage", "cd" * 32, lambda: list(range(1000)))
    path = cache.entry_path("stage", "cd" * 32)
    blob = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(blob[: len(blob) // 2])
    elif damage == "flip_a_byte":
        path.write_bytes(blob[:-5] + bytes([blob[-5] ^ 0xFF]) + blob[-4:])
    elif damage == "empty":
        path.write_bytes(b"")
    else:
        import hashlib

        payload = b"not a pickle" + pickle.dumps(1)
        path.write_bytes(cache_module.MAGIC + hashlib.sha256(payload).digest() + payload)
    again = StageCache(tmp_path, warn=warnings.append)
    assert again.get_or_compute("stage", "cd" * 32, lambda: list(range(1000))) == list(range(1000))
    assert again.stats.misses == {"stage": 1} and again.stats.corrupt == 1
    assert len(warnings) == 1 and str(path) in warnings[0] and "recomputing" in warnings[0]
    assert StageCache(tmp_path).read("stage", "cd" * 32) == list(range(1000))  # stored again, whole


def test_an_unwritable_cache_warns_once_and_the_work_goes_on(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache folder should be")
    warnings: list[str] = []
    cache = StageCache(blocker, warn=warnings.append)
    assert cache.get_or_compute("stage", "ef" * 32, lambda: 7) == 7
    assert cache.get_or_compute("stage", "ef" * 33, lambda: 8) == 8
    assert len(warnings) == 1 and "is a file, not a folder" in warnings[0] and not cache.enabled


@pytest.mark.parametrize("limit", [0, 3000, 10**9])
def test_prune_removes_least_recently_used_first_down_to_its_size(tmp_path: Path, limit: int) -> None:
    cache = StageCache(tmp_path)
    for k in range(6):
        key = f"{k:02d}" * 32
        cache.write("stage", key, bytes(900))
        os.utime(cache.entry_path("stage", key), (1000.0 + k, 1000.0 + k))
    cache.read("stage", "00" * 32)  # used just now: the newest
    sizes = {path.name: size for _, path, size, _ in cache.entries()}
    cache.prune(limit)
    kept = {path.name for _, path, _, _ in cache.entries()}
    assert sum(sizes[name] for name in kept) <= limit
    if limit == 3000:
        assert kept == {f"{k:02d}" * 32 + ".entry" for k in (0, 4, 5)}
    if limit >= 10**9:
        assert len(kept) == 6


@pytest.mark.parametrize("text,size", [("4096", 4096), ("500M", 500 * 1024**2), ("1.5g", int(1.5 * 1024**3)), ("2 kb", 2048)])
def test_sizes_read_with_binary_units(text: str, size: int) -> None:
    assert parse_size(text) == size


@pytest.mark.parametrize("text", ["", "big", "-3M", "5X"])
def test_a_bad_size_is_a_clear_error(text: str) -> None:
    with pytest.raises(CacheError, match="--max-size"):
        parse_size(text)


def test_the_default_cache_folder() -> None:
    assert default_cache_root({"CRACKLE_CACHE": "/a", "XDG_CACHE_HOME": "/b", "HOME": "/h"}) == Path("/a")
    assert default_cache_root({"XDG_CACHE_HOME": "/b", "HOME": "/h"}) == Path("/b/crackle")
    assert default_cache_root({"HOME": "/h"}) == Path("/h/.cache/crackle")


# --- what a change recomputes -------------------------------------------------------------------


def test_a_camera_change_recomputes_no_geometry(tmp_path: Path) -> None:
    cache = StageCache(tmp_path / "cache")
    first = graph_of(mesh_scene(tmp_path / "a"), cache)
    keys = [first.render_key(f, {}) for f in range(3)]
    for frame in range(3):
        first.objects_at(frame)
    assert geometry_misses(cache) > 0
    moved = StageCache(tmp_path / "cache")
    second = graph_of(mesh_scene(tmp_path / "a", fov=35.0), moved)
    for frame in range(3):
        second.objects_at(frame)
    assert geometry_misses(moved) == 0 and moved.stats.hits["frame_geometry"] > 0
    assert all(second.render_key(f, {}) != keys[f] for f in range(3))


def test_one_cracks_seed_recomputes_only_its_objects_stages(tmp_path: Path) -> None:
    cache = StageCache(tmp_path / "cache")
    before = graph_of(mesh_scene(tmp_path / "a", seed_left=3), cache)
    after = graph_of(mesh_scene(tmp_path / "b", seed_left=4), cache)
    assert before.mesh_key(0) == after.mesh_key(0)
    assert before.mapping_key(0, 0) != after.mapping_key(0, 0)
    assert before.mapping_key(1, 0) == after.mapping_key(1, 0)
    assert before.frame_key(1, 0.25) == after.frame_key(1, 0.25) and before.frame_key(0, 0.25) != after.frame_key(0, 0.25)


def test_a_mesh_edit_invalidates_and_a_touch_does_not(tmp_path: Path) -> None:
    path = mesh_scene(tmp_path / "a")
    keys = graph_of(path, StageCache(None))
    mesh_key, mapping_key = keys.mesh_key(0), keys.mapping_key(0, 0)
    cube = tmp_path / "a" / "cube.off"
    later = time.time() + 100
    os.utime(cube, (later, later))
    touched = graph_of(path, StageCache(None))
    assert touched.mesh_key(0) == mesh_key and touched.mapping_key(0, 0) == mapping_key
    cube.write_text(cube.read_text().replace("OFF", "OFF\n# an edit that changes the bytes", 1))
    edited = graph_of(path, StageCache(None))
    assert edited.mesh_key(0) != mesh_key and edited.mapping_key(0, 0) != mapping_key
    assert edited.mesh_key(1) == touched.mesh_key(1)  # the primitive is not the file


def test_a_still_object_and_a_finished_crack_are_one_entry_for_every_frame() -> None:
    graph = SceneGraph(load_scene(TINY, Atlas(ATLAS_ROOT)), Atlas(ATLAS_ROOT), StageCache(None))
    ground = {graph.frame_key(0, t) for t in (0.0, 0.5, 10.0)}
    ice = [graph.frame_key(1, t) for t in (0.0, 0.05, 0.5, 20.0, 30.0)]
    assert len(ground) == 1
    assert ice[0] == ice[1] != ice[2] != ice[3] == ice[4]  # before the start, growing, grown


def test_cached_geometry_is_the_computed_geometry_byte_for_byte(tmp_path: Path) -> None:
    computed = graph_of(mesh_scene(tmp_path / "a"), StageCache(tmp_path / "cache")).objects_at(1)
    cached = graph_of(mesh_scene(tmp_path / "a"), StageCache(tmp_path / "cache"))
    again = cached.objects_at(1)
    assert geometry_misses(cached.cache) == 0
    for a, b in zip(computed, again):
        for part in ("surface", "crack"):
            for name in ("vertices", "faces", "normals"):
                assert np.array_equal(getattr(getattr(a, part), name), getattr(getattr(b, part), name))


# --- one orchestration: what validates renders ------------------------------------------------------


def seeded_edit_scene(folder: Path, node: int) -> Path:
    text = TINY.read_text().replace("start_time = 0.1", f"start_time = 0.1\nseed = 7\nedits = [{{ node = {node}, delay = 0.1 }}]")
    path = folder / f"seeded_{node}.toml"
    path.write_text(text)
    return path


def test_edits_are_checked_against_the_reseeded_template(tmp_path: Path) -> None:
    from pipeline.crack.atlas import crack_template

    stored = Atlas(ATLAS_ROOT).load("ice/impact").pattern.node_count
    reseeded = crack_template(Atlas(ATLAS_ROOT), "ice/impact", None, 7).pattern.node_count
    assert reseeded < stored  # the case of the issue: 183 against 196
    with pytest.raises(
        SceneError, match=rf"cracks\[0\]\.edits\[0\]\.node: must be a node of the template \(0\.\.{reseeded - 1}\)"
    ):
        load_scene(seeded_edit_scene(tmp_path, stored - 1), Atlas(ATLAS_ROOT))
    scene = load_scene(seeded_edit_scene(tmp_path, reseeded - 1), Atlas(ATLAS_ROOT))
    graph = SceneGraph(scene, Atlas(ATLAS_ROOT), StageCache(None))
    graph.validate()
    assert graph.objects_at(3)[1].crack.faces.size > 0


@pytest.mark.parametrize(
    "option,value,field", [("--toward", "0,0,1", "--toward"), ("--seed", "3", "--seed"), ("--scale", "100", "--scale")]
)
def test_carve_reports_a_crack_problem_under_its_option(
    tmp_path: Path, capsys: pytest.CaptureFixture, option: str, value: str, field: str
) -> None:
    arguments = {"--toward": "1,0,0", "--scale": "0.5"}
    arguments[option] = value
    template = "stone/branching" if option != "--seed" else "glass/star"
    if option == "--seed":
        _strip_recipe(tmp_path / "atlas", template)
    atlas = ["--atlas", str(tmp_path / "atlas")] if option == "--seed" else []
    flat = [item for pair in arguments.items() for item in pair]
    status = crackle(
        [
            "carve",
            str(REPO / "tests" / "data" / "cube.off"),
            "--template",
            template,
            "--at",
            "0,0,1",
            *flat,
            "-o",
            str(tmp_path / "out.ply"),
            *atlas,
        ]
    )
    error = capsys.readouterr().err
    assert status == 2 and f"cube.off: {field}: " in error, error
    assert not (tmp_path / "out.ply").exists()


def _strip_recipe(root: Path, key: str) -> None:
    """A copy of the atlas whose ``key`` has no recipe (so it cannot be re-seeded)."""
    shutil.copytree(ATLAS_ROOT, root)
    path = root / f"{key}.toml"
    text = path.read_text()
    path.write_text(text[: text.index("[synthesis]")] if "[synthesis]" in text else text)


# --- sequences that resume -----------------------------------------------------------------------


def test_a_rerun_skips_every_frame_and_force_renders_them(tmp_path: Path) -> None:
    scene = load_scene(TINY, Atlas(ATLAS_ROOT))
    cache = StageCache(tmp_path / "cache")
    cold = render_sequence(scene, RenderRequest((0, 3), tmp_path / "out", "none", backend=FAKE), Atlas(ATLAS_ROOT), cache)
    assert cold.rendered == (0, 1, 2, 3) and not cold.skipped
    warm_cache = StageCache(tmp_path / "cache")
    warm = render_sequence(scene, RenderRequest((0, 3), tmp_path / "out", "none", backend=FAKE), Atlas(ATLAS_ROOT), warm_cache)
    assert warm.skipped == (0, 1, 2, 3) and not warm.rendered
    assert all(numbers["misses"] == 0 for numbers in warm.cache.values())  # nothing computed, only keys read
    forced = render_sequence(
        scene,
        RenderRequest((0, 3), tmp_path / "out", "none", backend=FAKE, force=True),
        Atlas(ATLAS_ROOT),
        StageCache(tmp_path / "cache"),
    )
    assert forced.rendered == (0, 1, 2, 3) and forced.cache["frame_geometry"]["misses"] == 0
    changed = load_scene(TINY, Atlas(ATLAS_ROOT))
    more = render_sequence(
        changed,
        RenderRequest((0, 3), tmp_path / "out", "none", resolution=(20, 10), backend=FAKE),
        Atlas(ATLAS_ROOT),
        StageCache(tmp_path / "cache"),
    )
    assert more.rendered == (0, 1, 2, 3)  # another resolution is another render key


def test_a_frame_that_fails_is_reported_and_the_rest_rendered(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CRACKLE_TEST_FAIL", "2")
    monkeypatch.setenv("CRACKLE_TEST_FAIL_DIR", str(tmp_path / "attempts"))
    scene = load_scene(TINY, Atlas(ATLAS_ROOT))
    summary = render_sequence(
        scene,
        RenderRequest((0, 3), tmp_path / "out", "none", backend="fake_backend:FailingRenderer", keep_going=True),
        Atlas(ATLAS_ROOT),
    )
    assert summary.rendered == (0, 1, 3) and [f for f, _ in summary.failed] == [2]
    assert "injected failure of frame 2" in summary.failed[0][1]
    assert not (tmp_path / "out" / "tiny_ice.0002.exr").exists()
    with pytest.raises(RuntimeError, match="injected"):
        render_sequence(
            scene, RenderRequest((2, 2), tmp_path / "out", "none", backend="fake_backend:FailingRenderer"), Atlas(ATLAS_ROOT)
        )


def cli(*args: str, env: dict | None = None, **options) -> subprocess.CompletedProcess[str]:
    environment = {**os.environ, "CRACKLE_ATLAS": str(ATLAS_ROOT), "PYTHONPATH": f"{REPO}{os.pathsep}{TESTS}", **(env or {})}
    return subprocess.run(
        [sys.executable, "-m", "pipeline.cli", *args],
        capture_output=True,
        text=True,
        env=environment,
        check=False,
        timeout=900,
        **options,
    )


def frame_bytes(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.glob("*.exr"))}


@pytest.fixture(scope="module")
def serial_frames(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    """tiny_ice rendered once, uninterrupted, without a cache: the reference of the tests below."""
    out = tmp_path_factory.mktemp("serial")
    result = cli("render", str(TINY), "--out", str(out), "--no-cache")
    assert result.returncode == 0, result.stderr
    return frame_bytes(out)


@pytest.mark.slow
def test_a_killed_render_resumes_to_the_same_bytes(tmp_path: Path, serial_frames: dict[str, bytes]) -> None:
    out, cache = tmp_path / "out", tmp_path / "cache"
    environment = {**os.environ, "CRACKLE_ATLAS": str(ATLAS_ROOT), "PYTHONPATH": str(REPO)}
    process = subprocess.Popen(
        [sys.executable, "-m", "pipeline.cli", "render", str(TINY), "--out", str(out), "--cache", str(cache)],
        env=environment,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 600
    while time.time() < deadline and not (out / "tiny_ice.0001.exr").exists():
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    done_before = set(frame_bytes(out))
    assert done_before and len(done_before) < 4, "the render finished before it could be killed"
    result = cli("render", str(TINY), "--out", str(out), "--cache", str(cache), "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["frames"]["skipped"] == len(done_before) and report["frames"]["rendered"] == 4 - len(done_before)
    # Issue 34: the first frame's scene build and the kernels' compile are reported too.
    seconds, kernels = report["seconds"], report["kernels"]
    assert seconds["scene_build"] > 0 and seconds["jit_compile"] >= 0 and seconds["mesh_update"] >= 0
    assert kernels["launched"] >= report["frames"]["rendered"] and len(kernels["compiled_at"]) <= 1  # its first frame
    assert frame_bytes(out) == serial_frames
    assert sorted(p.name for p in out.iterdir()) == sorted(serial_frames)  # no temporary left behind


@pytest.mark.slow
def test_two_renders_side_by_side_share_one_cache_and_one_folder(tmp_path: Path, serial_frames: dict[str, bytes]) -> None:
    environment = {**os.environ, "CRACKLE_ATLAS": str(ATLAS_ROOT), "PYTHONPATH": str(REPO)}
    command = [
        sys.executable,
        "-m",
        "pipeline.cli",
        "render",
        str(TINY),
        "--out",
        str(tmp_path / "out"),
        "--cache",
        str(tmp_path / "cache"),
    ]
    chunks = [
        subprocess.Popen(
            command + ["--frames", frames], env=environment, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for frames in ("0-3", "1-3")
    ]
    for process in chunks:
        _, error = process.communicate(timeout=900)
        assert process.returncode == 0, error
    assert frame_bytes(tmp_path / "out") == serial_frames
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(serial_frames)


# --- the farm -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "first,last,count,expected",
    [(0, 9, 3, [(0, 3), (4, 7), (8, 9)]), (5, 5, 4, [(5, 5)]), (0, 3, 8, [(0, 0), (1, 1), (2, 2), (3, 3)])],
)
def test_chunks_are_runs_of_consecutive_frames(first: int, last: int, count: int, expected: list) -> None:
    assert chunks_of(first, last, count) == expected


@pytest.mark.slow
def test_two_workers_render_the_serial_bytes(tmp_path: Path, serial_frames: dict[str, bytes]) -> None:
    result = cli(
        "render", str(TINY), "--out", str(tmp_path / "out"), "--cache", str(tmp_path / "cache"), "--workers", "2", "--json"
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["frames"] == {"rendered": 4, "skipped": 0, "failed": 0}
    assert report["seconds"]["scene_build"] > 0 and report["kernels"]["launched"] >= 4  # the workers' own, added up
    assert frame_bytes(tmp_path / "out") == serial_frames
    assert "4/4" in result.stderr  # one progress bar for the whole sequence


@pytest.mark.slow
@pytest.mark.parametrize("fail_times,failed", [(1, []), (1000, [2])])
def test_a_failing_frame_is_retried_on_the_farm_then_reported(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fail_times: int, failed: list[int]
) -> None:
    monkeypatch.setenv("CRACKLE_TEST_FAIL", "2")
    monkeypatch.setenv("CRACKLE_TEST_FAIL_TIMES", str(fail_times))
    monkeypatch.setenv("CRACKLE_TEST_FAIL_DIR", str(tmp_path / "attempts"))
    monkeypatch.setenv("PYTHONPATH", f"{REPO}{os.pathsep}{TESTS}")
    summary = render_on_cluster(
        TINY,
        RenderRequest((0, 3), tmp_path / "out", "none", backend="fake_backend:FailingRenderer"),
        tmp_path / "cache",
        ATLAS_ROOT,
        Farm(workers=2),
    )
    attempts = (tmp_path / "attempts" / "frame-2").read_text().split()
    assert [f for f, _ in summary.failed] == failed
    assert len(attempts) == (2 if fail_times == 1 else 3)  # the first try, then one or two retries
    assert set(summary.rendered) == {0, 1, 3} | ({2} if not failed else set())
    # Where the retry runs is a preference, not a pin (see pipeline.stages.farm): on a loaded machine
    # Dask's work stealing may hand it back to the idle worker that failed it, and it then
    # succeeds there too; a pin would hang the farm if that other worker were lost.


def test_the_cache_commands(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    cache = StageCache(tmp_path / "cache")
    graph = graph_of(mesh_scene(tmp_path / "a"), cache)
    graph.objects_at(0)
    cache.record_run("render")
    assert crackle(["cache", "info", "--cache", str(tmp_path / "cache"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["stages"]["mapping"]["entries"] == 2 and info["last_run"]["stages"]["mapping"]["misses"] == 2
    assert crackle(["cache", "info", "--cache", str(tmp_path / "cache")]) == 0
    assert "frame_geometry" in capsys.readouterr().out
    assert crackle(["cache", "prune", "--cache", str(tmp_path / "cache"), "--max-size", "1K"]) == 0
    assert sum(size for _, _, size, _ in cache.entries()) <= 1024
    assert crackle(["cache", "clear", "--cache", str(tmp_path / "cache")]) == 0
    assert cache.entries() == []
    assert crackle(["cache", "prune", "--cache", str(tmp_path / "cache"), "--max-size", "lots"]) == 2


def test_a_backend_that_cannot_be_loaded_is_a_clear_error() -> None:
    from pipeline.render.backend import RenderError, open_renderer

    scene = load_scene(TINY, Atlas(ATLAS_ROOT))
    with pytest.raises(RenderError, match="'no_such_module:Renderer' cannot be loaded"):
        open_renderer(scene, (), "none", backend="no_such_module:Renderer")


def test_a_timing_edit_off_the_template_is_reported_under_its_field() -> None:
    import dataclasses

    from pipeline.scene.model import TimingEdit

    scene = load_scene(TINY, Atlas(ATLAS_ROOT))
    ice = scene.objects[1]
    crack = dataclasses.replace(ice.cracks[0], edits=(TimingEdit(10_000, 0.1),))
    broken = dataclasses.replace(scene, objects=(scene.objects[0], dataclasses.replace(ice, cracks=(crack,))))
    graph = SceneGraph(broken, Atlas(ATLAS_ROOT), StageCache(None))
    with pytest.raises(SceneError, match=r"objects\[1\]\.cracks\[0\]\.edits: node 10000 is not a node of ice/impact"):
        graph.frame_key(1, 0.5)


def test_an_unreachable_scheduler_is_a_clear_error(tmp_path: Path) -> None:
    from pipeline.stages.farm import FarmError

    with pytest.raises(FarmError, match="cannot use the scheduler at tcp://127.0.0.1:9"):
        render_on_cluster(
            TINY,
            RenderRequest((0, 1), tmp_path / "out", "none", backend=FAKE),
            None,
            ATLAS_ROOT,
            Farm(scheduler="tcp://127.0.0.1:9", connect_timeout="2s"),
        )


def test_a_cluster_without_workers_is_a_clear_error(tmp_path: Path) -> None:
    from distributed import LocalCluster

    from pipeline.stages.farm import FarmError

    with LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster:
        with pytest.raises(FarmError, match="has no workers: start some with `dask worker"):
            render_on_cluster(
                TINY,
                RenderRequest((0, 1), tmp_path / "out", "none", backend=FAKE),
                None,
                ATLAS_ROOT,
                Farm(scheduler=cluster.scheduler_address),
            )


def test_cache_entries_are_readable_by_the_farm(tmp_path: Path) -> None:
    cache = StageCache(tmp_path)
    cache.write("stage", "aa" * 32, 1)
    mask = os.umask(0o022)
    os.umask(mask)
    assert cache.entry_path("stage", "aa" * 32).stat().st_mode & 0o777 == 0o666 & ~mask


def test_a_negative_scale_given_in_code_is_reported_under_scale() -> None:
    from pipeline.errors import CrackSetupError
    from pipeline.geometry.primitives import primitive_mesh
    from pipeline.scene.model import CrackSpec
    from pipeline.stages.cracking import prepare_crack

    spec = CrackSpec("stone/branching", None, at=(0.0, 0.0, 0.5), ray=None, toward=(1.0, 0.0, 0.0), scale=-1.0)
    with pytest.raises(CrackSetupError, match="must be a number > 0") as raised:
        prepare_crack(primitive_mesh("box", (1.0, 1.0, 1.0)), spec, Atlas(ATLAS_ROOT))
    assert raised.value.field == "scale"


def test_a_template_is_parsed_once_then_read_from_the_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 34, part 2: validation, the graph's template stage and the mapping share one lookup;
    with a warm stage cache a new process parses no template file at all (the pan glass's took
    3.9 s each time)."""
    from pipeline.crack import atlas as atlas_module
    from pipeline.stages.graph import checked_scene

    parsed: list[Path] = []
    real = atlas_module.read_template

    def counting(path: Path, expected_key: str | None = None):
        parsed.append(Path(path))
        return real(path, expected_key)

    monkeypatch.setattr(atlas_module, "read_template", counting)
    atlas = Atlas(ATLAS_ROOT)
    for run in ("cold", "warm"):
        atlas_module._PARSED.clear()  # a new process: nothing parsed yet
        parsed.clear()
        cache = StageCache(tmp_path / "cache")
        scene = checked_scene(TINY, atlas, cache, geometry=True)
        graph = SceneGraph(scene, atlas, cache)
        for index in range(len(scene.objects)):
            graph.prepared(index)  # maps every crack (the mapping stage reads its template)
        templates = {crack.template for spec in scene.objects for crack in spec.cracks}
        assert len(parsed) == (len(templates) if run == "cold" else 0), (run, parsed)


def test_the_frames_on_disk_are_those_of_this_render(tmp_path: Path) -> None:
    """What a farm stopped by a full disk reports as written: frames whole on disk with this
    render's key (a chunk cancelled for the disk may have written some and reported nothing)."""
    from pipeline.stages.farm import frames_on_disk

    atlas = Atlas(ATLAS_ROOT)
    scene = load_scene(TINY, atlas)
    request = RenderRequest((0, 3), tmp_path, "none", backend=FAKE)
    render_sequence(scene, RenderRequest((1, 2), tmp_path, "none", backend=FAKE), atlas)
    graph = SceneGraph(scene, atlas, StageCache(None))
    assert frames_on_disk(graph, request) == {1, 2}
    assert frames_on_disk(graph, dataclasses.replace(request, spp=7)) == set()  # another render's frames
    (tmp_path / "tiny_ice.0002.exr").write_bytes((tmp_path / "tiny_ice.0002.exr").read_bytes()[:-100])  # truncated
    assert frames_on_disk(graph, request) == {1}


@pytest.mark.parametrize(
    "timing", [{"duration": 2.0}, {"start_time": 0.3}, {"growth_time": 0.1}, {"edits": ({"node": 3, "delay": 0.2},)}]
)
def test_a_timing_change_re_times_the_cached_sweep_instead_of_redoing_it(tmp_path: Path, timing: dict) -> None:
    """Issue 35: start_time, duration, speed, growth_time and edits move nothing on the surface."""
    from pipeline.scene.model import TimingEdit
    from pipeline.stages.cracking import prepare_crack

    scene = load_scene(REPO / "tests" / "data" / "scenes" / "tiny_ice.toml")
    cache = StageCache(tmp_path / "cache")
    atlas = Atlas(ATLAS_ROOT)
    first = SceneGraph(scene, atlas, cache)
    first.mapping(1, 0)
    assert cache.stats.misses.get("mapping") == 1
    spec = scene.objects[1]
    fields = {k: tuple(TimingEdit(**e) for e in v) if k == "edits" else v for k, v in timing.items()}
    if "duration" in fields:
        fields["speed"] = None
    changed = dataclasses.replace(spec.cracks[0], **fields)
    retimed = dataclasses.replace(scene, objects=(scene.objects[0], dataclasses.replace(spec, cracks=(changed,))))
    second = SceneGraph(retimed, atlas, cache)
    crack = second.mapping(1, 0)
    assert cache.stats.misses.get("mapping") == 1 and cache.stats.hits.get("mapping") == 1  # the sweep was reused
    assert second.mapping_key(1, 0) != first.mapping_key(1, 0) and second.sweep_key(1, 0) == first.sweep_key(1, 0)
    # Exactly what preparing the changed crack from scratch gives.
    whole = prepare_crack(second.mesh(1), changed, atlas, np.linalg.inv(spec.to_world()), spec.scale)
    np.testing.assert_array_equal(crack.timing.start, whole.timing.start)
    assert crack.timing.end_time == whole.timing.end_time
    assert (
        not np.array_equal(crack.timing.start, first.mapping(1, 0).timing.start)
        or crack.timing.end_time != first.mapping(1, 0).timing.end_time
    )
    for ours, theirs in zip(crack.chains, whole.chains):
        np.testing.assert_array_equal(ours.points, theirs.points)
        np.testing.assert_array_equal(ours.sections, theirs.sections)


def test_a_bad_timing_is_still_reported_under_its_field(tmp_path: Path) -> None:
    scene = load_scene(REPO / "tests" / "data" / "scenes" / "tiny_ice.toml")
    spec = scene.objects[1]
    from pipeline.scene.model import TimingEdit

    bad = dataclasses.replace(spec.cracks[0], edits=(TimingEdit(node=99999, delay=0.5),))
    graph = SceneGraph(
        dataclasses.replace(scene, objects=(scene.objects[0], dataclasses.replace(spec, cracks=(bad,)))),
        Atlas(ATLAS_ROOT),
        StageCache(tmp_path / "cache"),
    )
    with pytest.raises(SceneError, match=r"objects\[1\]\.cracks\[0\]\.edits: node 99999 is not a node"):
        graph.validate()
