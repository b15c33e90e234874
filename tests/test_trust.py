"""Issue 31: nothing lost, nothing passed in silence. Each test reproduces one class of defect an
adversarial study found (every one of them failed on the main branch before this issue)."""

from __future__ import annotations

import functools
import json
import os
import shutil
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT, REPO
from helpers.cli import run_crackle

from pipeline.render.exr import read_exr, write_exr
from pipeline.stages.cache import MARKER, CacheError, StageCache, parse_size
from pipeline.stages.request import RenderRequest

TINY = REPO / "tests" / "data" / "scenes" / "tiny_ice.toml"
CUBE = REPO / "tests" / "data" / "cube.off"
BUNNY = REPO / "tests" / "data" / "bunny00.off"


crackle = functools.partial(run_crackle, timeout=300)


def tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` by relative path, with its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# --- 1. data loss: the cache --------------------------------------------------------------------


@pytest.mark.parametrize("action", [["clear"], ["prune", "--max-size", "0"], ["info"]])
def test_cache_commands_refuse_a_folder_that_is_not_a_cache(tmp_path: Path, action: list[str]) -> None:
    home = tmp_path / "home"
    (home / "documents").mkdir(parents=True)
    (home / "documents" / "thesis.tex").write_text("years of work")
    (home / "mesh").mkdir()  # a folder named like a stage, holding a user's file
    (home / "mesh" / "bunny.off").write_text("OFF")
    before = tree(home)
    for how in (["--cache", str(home)], []):
        result = crackle("cache", *action, *how, env={"CRACKLE_CACHE": str(home)})
        assert result.returncode == 2 and f"--cache {home}: is not a crackle cache" in result.stderr, result.stderr
        assert "Traceback" not in result.stderr
    assert tree(home) == before


def test_clear_and_prune_remove_only_crackles_entries_and_say_what(tmp_path: Path) -> None:
    root = tmp_path / "cache"
    cache = StageCache(root)
    for k in range(4):
        cache.write("mapping", f"{k:02x}" * 32, bytes(1000))
    assert (root / MARKER).read_text().startswith("Signature: 8a477f597d28d172789f06886806bc55")
    (root / "notes.txt").write_text("a note the user keeps beside the cache")
    result = crackle("cache", "prune", "--max-size", "2500", "--cache", str(root))
    assert result.returncode == 0 and "removed 2 entries" in result.stdout, result.stdout + result.stderr
    result = crackle("cache", "clear", "--cache", str(root))
    assert result.returncode == 0 and "removed 2 entries (2.1 KiB)" in result.stdout, (
        result.stdout
    )  # 1000 bytes and a header each
    assert sorted(p.name for p in root.iterdir()) == [MARKER, "notes.txt"]


def test_a_cache_of_an_older_crackle_is_recognised_and_marked(tmp_path: Path) -> None:
    root = tmp_path / "old"
    (root / "mesh" / "ab").mkdir(parents=True)
    (root / "mesh" / "ab" / ("ab" * 32 + ".entry")).write_bytes(b"crackle-cache 1\n" + bytes(40))
    (root / "last-run.json").write_text("{}")
    cache = StageCache(root)
    assert cache.read("mesh", "ab" * 32) is not None  # an older entry is a miss...
    assert not (root / "mesh" / "ab" / ("ab" * 32 + ".entry")).exists()  # ...and goes, to be stored anew
    cache.write("mesh", "cd" * 32, 1)
    assert (root / MARKER).is_file() and StageCache(root).read("mesh", "cd" * 32) == 1


def test_a_cache_that_cannot_remove_says_so(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cache = StageCache(tmp_path / "cache")
    cache.write("mesh", "ab" * 32, bytes(100))

    def read_only(self: Path, missing_ok: bool = False) -> None:
        raise OSError(30, "Read-only file system", str(self))

    monkeypatch.setattr(Path, "unlink", read_only)
    removal = cache.clear()
    assert removal.removed == 0 and removal.failed == 1 and "Read-only file system" in removal.reason


def test_the_cache_stores_nothing_in_a_folder_that_is_not_its_own(tmp_path: Path) -> None:
    (tmp_path / "photos").mkdir()
    warnings: list[str] = []
    cache = StageCache(tmp_path, warn=warnings.append)
    assert cache.get_or_compute("mesh", "ab" * 32, lambda: 7) == 7
    assert not cache.enabled and "is not a crackle cache" in warnings[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["photos"]


def test_an_entry_copied_over_another_fails_its_checksum(tmp_path: Path) -> None:
    warnings: list[str] = []
    cache = StageCache(tmp_path / "cache", warn=warnings.append)
    cache.write("mapping", "aa" * 32, "the mapping of crack A")
    cache.write("mapping", "bb" * 32, "the mapping of crack B")
    shutil.copy(cache.entry_path("mapping", "aa" * 32), cache.entry_path("mapping", "bb" * 32))
    assert cache.get_or_compute("mapping", "bb" * 32, lambda: "recomputed B") == "recomputed B"
    assert cache.stats.corrupt == 1 and "another entry copied over it" in warnings[0]


@pytest.mark.parametrize("text", ["1" + "0" * 309, "2000000000000G", "1" * 45])
def test_sizes_beyond_what_a_disk_holds_are_clear_errors(text: str) -> None:
    with pytest.raises(CacheError, match="--max-size"):
        parse_size(text)


# --- 1. data loss: reference sets ------------------------------------------------------------------


def tiny_scene(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(TINY, folder / "tiny_ice.toml")
    return folder / "tiny_ice.toml"


@pytest.fixture(scope="module")
def blessed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A tiny scene and its set: frames 2-3 at 24x16, 16 spp."""
    scene = tiny_scene(tmp_path_factory.mktemp("blessed"))
    result = crackle("reference", "bless", str(scene), "--frames", "2-3", "--resolution", "24x16", "--spp", "16")
    assert result.returncode == 0, result.stderr
    return scene, scene.parent / "references" / "tiny_ice"


def test_a_bless_that_fails_leaves_the_old_set_byte_for_byte(
    blessed: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from pipeline.check import reference
    from pipeline.check.reference import ReferenceSettings, bless
    from pipeline.crack.atlas import Atlas
    from pipeline.render.variants import choose_variant
    from pipeline.scene.loader import load_scene

    scene_path, folder = blessed
    copy = tmp_path / "set"
    shutil.copytree(folder, copy)
    (copy / "README.txt").write_text("kept")
    before = tree(copy)
    real = reference.render_sequence

    def dies_after_one_frame(scene, request, *args, **kwargs):
        real(scene, request.chunk(request.frames[0], request.frames[0]), *args, **kwargs)
        raise KeyboardInterrupt  # killed half-way, after a frame was written

    monkeypatch.setattr(reference, "render_sequence", dies_after_one_frame)
    scene = load_scene(scene_path, Atlas(ATLAS_ROOT))
    with pytest.raises(KeyboardInterrupt):
        bless(scene, copy, ReferenceSettings((2, 3), (24, 16), 16), choose_variant("auto"), Atlas(ATLAS_ROOT))
    assert tree(copy) == before
    assert [p.name for p in tmp_path.iterdir()] == ["set"]  # no staging folder left behind
    monkeypatch.setattr(reference, "render_sequence", real)
    bless(scene, copy, ReferenceSettings((3, 3), (24, 16), 16), choose_variant("auto"), Atlas(ATLAS_ROOT))
    assert sorted(p.name for p in copy.iterdir()) == ["README.txt", "provenance.json", "tiny_ice.0003.exr"]


def test_check_refuses_a_set_whose_frames_disagree_with_its_provenance(blessed: tuple[Path, Path], tmp_path: Path) -> None:
    scene, folder = blessed
    mixed = tmp_path / "mixed"
    shutil.copytree(folder, mixed)
    # A frame of other settings put into the set by hand (another size's render: another key and bytes).
    other = tmp_path / "other"
    assert (
        crackle("render", str(scene), "--frames", "3-3", "--resolution", "24x16", "--spp", "4", "--out", str(other)).returncode
        == 0
    )
    shutil.copy(other / "tiny_ice.0003.exr", mixed / "tiny_ice.0003.exr")
    result = crackle("reference", "check", str(scene), "--reference", str(mixed))
    assert result.returncode == 2 and "tiny_ice.0003.exr: frame 3 is not the frame provenance.json records" in result.stderr
    (mixed / "tiny_ice.0003.exr").unlink()
    shutil.copy(other / "tiny_ice.0003.exr", mixed / "tiny_ice.0007.exr")
    result = crackle("reference", "check", str(scene), "--reference", str(mixed))
    assert result.returncode == 2 and "frame 7 is not one of the set's frames 2-3" in result.stderr


def test_the_printed_bless_command_and_a_plain_bless_keep_the_sets_settings(blessed: tuple[Path, Path], tmp_path: Path) -> None:
    scene, folder = blessed
    changed = tmp_path / "changed"
    changed.mkdir()
    (changed / "tiny_ice.toml").write_text(scene.read_text().replace("irradiance = 2.5", "irradiance = 4.0"))
    own = tmp_path / "set"
    shutil.copytree(folder, own)
    result = crackle("reference", "check", str(changed / "tiny_ice.toml"), "--reference", str(own))
    assert result.returncode == 1
    command = result.stderr.split("bless it again: ")[1].strip()
    assert "--frames 2-3 --resolution 24x16 --spp 16 --variant" in command and "--seed 5" in command
    before = json.loads((own / "provenance.json").read_text())["settings"]
    assert crackle("reference", "bless", str(changed / "tiny_ice.toml"), "--reference", str(own)).returncode == 0
    after = json.loads((own / "provenance.json").read_text())
    assert after["settings"] == before  # not every frame of the scene at full size
    assert sorted(p.name for p in own.glob("*.exr")) == ["tiny_ice.0002.exr", "tiny_ice.0003.exr"]


# --- 2. checks that cannot be blinded ------------------------------------------------------------


def frame_file(path: Path, beauty: np.ndarray, extra: dict | None = None, header: dict | None = None) -> Path:
    h, w = beauty.shape[:2]
    layers = {"beauty": np.concatenate([beauty, np.ones((h, w, 1))], axis=-1), **(extra or {})}
    return write_exr(path, layers, header or {})


@pytest.mark.parametrize("poison", ["nan", "inf", "negative_variance", "nan_variance"])
def test_one_poisoned_value_does_not_pass_a_different_frame(tmp_path: Path, poison: str) -> None:
    from pipeline.check.diff import diff

    rng = np.random.default_rng(3)
    reference = rng.uniform(0.2, 0.8, (16, 16, 3))
    test = 1.0 - reference  # a completely different frame
    noisy = poison.endswith("variance")
    variance = {"variance": np.full((16, 16, 3), 1e-3)} if noisy else {}
    if poison == "nan":
        test[0, 0, 0] = np.nan
    elif poison == "inf":
        test[4, 4, 1] = np.inf
    elif poison == "negative_variance":
        variance["variance"][2, 2, 0] = -1.0
    else:
        variance["variance"][2, 2, 0] = np.nan
    frame_file(tmp_path / "a.0001.exr", reference, variance, {"spp": 16})
    frame_file(tmp_path / "b.0001.exr", test, variance, {"spp": 16})
    report = diff(tmp_path / "a.0001.exr", tmp_path / "b.0001.exr")
    assert not report.passed
    text = json.dumps(report.as_dict(), allow_nan=False)  # valid JSON: no NaN literal (this raises on one)
    json.loads(text, parse_constant=lambda name: pytest.fail(f"{name} in the JSON"))
    why = " ".join(report.frames[0].failures)
    assert ("NaN or infinite on one side" in why) if not noisy else ("noise estimate is damaged" in why)


def test_the_same_nan_on_both_sides_is_no_difference(tmp_path: Path) -> None:
    from pipeline.check.diff import diff

    image = np.full((8, 8, 3), 0.5)
    image[1, 1] = np.nan
    frame_file(tmp_path / "a.exr", image)
    frame_file(tmp_path / "b.exr", image)
    report = diff(tmp_path / "a.exr", tmp_path / "b.exr")
    assert report.passed and report.frames[0].metrics["invalid"]["R"] == {"reference": 1, "test": 1}


def test_nan_against_minus_infinity_is_a_difference(tmp_path: Path) -> None:
    from pipeline.check.diff import diff

    image = np.full((8, 8, 3), 0.5)
    image[1, 1, 0] = np.nan
    frame_file(tmp_path / "a.exr", image)
    image[1, 1, 0] = -np.inf
    frame_file(tmp_path / "b.exr", image)
    report = diff(tmp_path / "a.exr", tmp_path / "b.exr")
    assert not report.passed and report.frames[0].metrics["invalid"]["R"]["mismatched"] == 1


def test_diff_json_of_a_nan_frame_is_valid_json(tmp_path: Path) -> None:
    image = np.full((8, 8, 3), 0.5)
    frame_file(tmp_path / "a.exr", image)
    image[0, 0] = np.nan
    frame_file(tmp_path / "b.exr", image)
    result = crackle("diff", str(tmp_path / "a.exr"), str(tmp_path / "b.exr"), "--json")
    assert result.returncode == 1 and json.loads(result.stdout)["passed"] is False


def test_two_files_of_one_frame_number_are_an_error_naming_both(tmp_path: Path) -> None:
    for side in ("ref", "test"):
        (tmp_path / side).mkdir()
        frame_file(tmp_path / side / "shot.0001.exr", np.full((4, 4, 3), 0.5))
    frame_file(tmp_path / "test" / "shot.1.exr", np.full((4, 4, 3), 0.9))
    result = crackle("diff", str(tmp_path / "ref"), str(tmp_path / "test"))
    assert result.returncode == 2 and "shot.0001.exr and shot.1.exr are both frame 1" in result.stderr, result.stderr


@pytest.mark.parametrize("damage", ["truncate", "flip_a_pixel_byte", "no_checksum"])
def test_a_rerun_renders_a_damaged_frame_again(tmp_path: Path, damage: str) -> None:
    out = tmp_path / "out"
    options = ["render", str(TINY), "--frames", "2-3", "--resolution", "24x16", "--spp", "1", "--out", str(out), "--json"]
    assert crackle(*options).returncode == 0
    frame = out / "tiny_ice.0003.exr"
    blob = frame.read_bytes()
    if damage == "truncate":
        frame.write_bytes(blob[: len(blob) - 200])
    elif damage == "flip_a_pixel_byte":
        frame.write_bytes(blob[:-300] + bytes([blob[-300] ^ 0x01]) + blob[-299:])
    else:  # a frame of ours, rewritten without its checksum (by another tool, say)
        channels, header = read_exr(frame)
        import OpenEXR

        header = {k: v for k, v in header.items() if k in ("renderKey", "compression", "type")}
        OpenEXR.File(header, channels).write(str(frame))
    summary = json.loads(crackle(*options).stdout)
    assert summary["frames"] == {"rendered": 1, "skipped": 1, "failed": 0}
    assert read_exr(frame)[1]["pixelsSha256"]


# --- 3. faults that must stop cleanly ------------------------------------------------------------


@pytest.mark.parametrize("workers", [[], ["--workers", "2"]])
def test_a_full_disk_stops_the_render_names_the_file_and_says_what_was_written(tmp_path: Path, workers: list[str]) -> None:
    size_of = tmp_path / "one"
    options = ["render", str(TINY), "--resolution", "40x24", "--spp", "1", "--no-cache"]
    assert crackle(*options, "--frames", "0-0", "--out", str(size_of)).returncode == 0
    room = int((size_of / "tiny_ice.0000.exr").stat().st_size * 1.02)  # one frame fits; no file may grow beyond
    out = tmp_path / "out"
    result = crackle(*options, "--frames", "0-3", "--out", str(out), *workers, limit_bytes=room)
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    assert "cannot write the frame" in result.stderr and "stopped there" in result.stderr
    on_disk = sorted(p.name for p in out.glob("*.exr"))
    assert f"wrote {len(on_disk)} frame(s)" in result.stdout, result.stdout
    assert not [p for p in out.iterdir() if p.name.startswith(".crackle-tmp")]


def test_a_scheduler_address_that_is_no_address_is_a_clear_error() -> None:
    for address in ("not an address", "tcp://127.0.0.1:99999"):
        result = crackle("render", str(TINY), "--scheduler", address, "--out", "/tmp/never")
        assert result.returncode == 2 and "is not a scheduler address" in result.stderr and "Traceback" not in result.stderr


def test_a_farm_left_without_workers_stops_with_a_clear_error() -> None:
    import time

    from distributed import Client, LocalCluster

    from pipeline.stages.farm import FarmStalled, _collect

    with LocalCluster(n_workers=0, processes=False, dashboard_address=None) as cluster, Client(cluster) as client:
        future = client.submit(time.sleep, 0.1, pure=False)  # waits: every worker has gone
        began = time.monotonic()
        with pytest.raises(FarmStalled, match="has had no worker for 2 s with 1 chunk"):
            _collect(client, {future: ((0, 0), 1, None)}, [], TINY, (), no_worker_timeout=2.0)
        assert time.monotonic() - began < 30


def test_an_empty_movie_is_an_error_and_replaces_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import imageio.v2 as imageio_v2

    from pipeline.preview import PreviewError, write_movie

    class WritesNothing:
        def append_data(self, picture: np.ndarray) -> None:
            pass

        def close(self) -> None:
            pass

    out = tmp_path / "shot.mp4"
    out.write_bytes(b"the movie of yesterday")
    monkeypatch.setattr(imageio_v2, "get_writer", lambda *args, **kwargs: WritesNothing())
    with pytest.raises(PreviewError, match="the movie came out empty"):
        write_movie(out, [np.zeros((8, 8, 3), np.uint8)] * 3, 24.0)
    assert out.read_bytes() == b"the movie of yesterday"


@pytest.mark.parametrize("fps", [-5.0, float("nan"), 1e6])
def test_a_frame_rate_in_a_header_that_is_no_rate_is_a_clear_error(tmp_path: Path, fps: float) -> None:
    for n in (1, 2):
        frame_file(tmp_path / f"shot.{n:04d}.exr", np.full((8, 8, 3), 0.3 * n), header={"fps": fps})
    result = crackle("preview", str(tmp_path), "-o", str(tmp_path / "shot.gif"))
    assert result.returncode == 2 and "its header's fps is" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "shot.gif").exists()


@pytest.mark.parametrize(
    "option,message",
    [
        (["--exposure", "2000"], "--exposure 2000: give a number of stops"),
        (["--columns", "5000000", "--sheet"], "--columns 5000000: give 1 to 256"),
        (["--fps", "1e-7"], "--fps"),
    ],
)
def test_preview_numbers_beyond_what_it_can_honour(tmp_path: Path, option: list[str], message: str) -> None:
    frame_file(tmp_path / "shot.0001.exr", np.full((8, 8, 3), 0.3))
    out = "sheet.png" if "--sheet" in option else "shot.gif"
    result = crackle("preview", str(tmp_path), "-o", str(tmp_path / out), *option)
    assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr, result.stderr


# --- 4. bounded reading of anything a path can name ------------------------------------------------


@pytest.fixture
def fifo(tmp_path: Path) -> Path:
    path = tmp_path / "pipe.toml"
    os.mkfifo(path)
    return path


def linked(tmp_path: Path, target: str, name: str) -> Path:
    link = tmp_path / name
    link.symlink_to(target)
    return link


@pytest.mark.parametrize(
    "what", ["scene_fifo", "scene_zero", "template_fifo", "recipes_urandom", "mesh_zero", "diff_fifo", "carve_mesh_fifo"]
)
def test_devices_and_pipes_are_refused_not_read(tmp_path: Path, fifo: Path, what: str) -> None:
    if what == "scene_fifo":
        args = ["validate", str(fifo)]
    elif what == "scene_zero":
        args = ["validate", str(linked(tmp_path, "/dev/zero", "zero.toml"))]
    elif what == "template_fifo":
        scene = tiny_scene(tmp_path / "scene")
        scene.write_text(scene.read_text().replace('template = "ice/impact"', f'template_file = "{fifo}"'))
        args = ["validate", str(scene)]
    elif what == "recipes_urandom":
        args = [
            "atlas",
            "--atlas",
            str(tmp_path / "atlas"),
            "build",
            "--recipes",
            str(linked(tmp_path, "/dev/urandom", "recipes.toml")),
        ]
    elif what == "mesh_zero":
        scene = tmp_path / "scene.toml"
        scene.write_text(
            TINY.read_text().replace(
                'primitive = "pane"\nsize = [4.0, 4.0, 0.3]', f'mesh = "{linked(tmp_path, "/dev/zero", "zero.off")}"'
            )
        )
        args = ["validate", str(scene)]
    elif what == "diff_fifo":
        pipe = tmp_path / "frame.exr"
        os.mkfifo(pipe)
        frame_file(tmp_path / "ref.exr", np.full((4, 4, 3), 0.5))
        args = ["diff", str(tmp_path / "ref.exr"), str(pipe)]
    else:
        pipe = tmp_path / "mesh.off"
        os.mkfifo(pipe)
        args = [
            "carve",
            str(pipe),
            "--template",
            "stone/branching",
            "--at",
            "0,0,1",
            "--toward",
            "1,0,0",
            "-o",
            str(tmp_path / "out.ply"),
        ]
    result = crackle(*args, timeout=60)
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    assert "not a regular file" in result.stderr, result.stderr


def test_a_mesh_side_file_that_never_ends_is_not_read(tmp_path: Path) -> None:
    import trimesh

    from pipeline.geometry.mesh_files import load_mesh

    cube = trimesh.creation.box()
    (tmp_path / "cube.obj").write_text("mtllib /dev/zero\n" + cube.export(file_type="obj"))
    assert len(load_mesh(tmp_path / "cube.obj").mesh.faces) == 12  # the materials are skipped, not read forever


def png_header(width: int, height: int) -> bytes:
    """A PNG whose header claims ``width x height`` pixels and which holds none."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    end = struct.pack(">I", 0) + b"IEND" + struct.pack(">I", zlib.crc32(b"IEND"))
    return b"\x89PNG\r\n\x1a\n" + chunk + end


def test_a_texture_whose_header_claims_too_much_is_refused(tmp_path: Path) -> None:
    (tmp_path / "huge.png").write_bytes(png_header(40000, 40000))
    scene = tiny_scene(tmp_path)
    scene.write_text(
        scene.read_text().replace(
            'material = { type = "stone", color = [0.03, 0.05, 0.08] }', 'material = { type = "stone", texture = "huge.png" }'
        )
    )
    result = crackle("validate", str(scene))
    assert result.returncode == 2 and "claims 40,000 x 40,000 pixels" in result.stderr, result.stderr
    assert "objects[0].material.texture.file" in result.stderr


@pytest.mark.parametrize(
    "name,content,message",
    [
        ("claims.off", b"OFF\n2000000000 10 0\n0 0 0\n", "claims 2,000,000,000 vertices"),
        (
            "claims.ply",
            b"ply\nformat binary_little_endian 1.0\nelement vertex 2000000000\nproperty float x\nproperty float y\n"
            b"property float z\nend_header\n" + bytes(64),
            "claims 2,000,000,000 of element 'vertex'",
        ),
        ("sparse.ply", None, "12.0 GiB, more than crackle reads"),
    ],
)
def test_mesh_headers_that_claim_more_than_the_file_holds(tmp_path: Path, name: str, content: bytes | None, message: str) -> None:
    path = tmp_path / name
    if content is None:
        with path.open("wb") as stream:
            stream.truncate(12 * 2**30)  # sparse: no disk used
    else:
        path.write_bytes(content)
    result = crackle(
        "carve",
        str(path),
        "--template",
        "stone/branching",
        "--at",
        "0,0,1",
        "--toward",
        "1,0,0",
        "-o",
        str(tmp_path / "out.ply"),
        timeout=60,
    )
    assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr, result.stderr


def test_names_longer_than_the_file_system_allows(tmp_path: Path) -> None:
    scene = tiny_scene(tmp_path)
    long = "m" * 300 + ".off"
    scene.write_text(scene.read_text().replace('primitive = "pane"\nsize = [4.0, 4.0, 0.3]', f'mesh = "{long}"'))
    result = crackle("validate", str(scene))
    assert result.returncode == 2 and "File name too long" in result.stderr and "Traceback" not in result.stderr


def test_a_film_larger_than_memory_is_refused_before_rendering() -> None:
    from pipeline.render.backend import film_memory_bytes

    result = crackle("render", str(TINY), "--resolution", "9000x9000", "--out", "/tmp/never-rendered", timeout=120)
    assert result.returncode == 2 and "GiB of memory" in result.stderr and "Traceback" not in result.stderr, result.stderr
    assert film_memory_bytes(9000, 9000, 13, variance=True) > 8 * 2**30


# --- 5. numbers at the edges -------------------------------------------------------------------


@pytest.mark.parametrize(
    "old,new,field",
    [
        ("translate = [0.0, 0.0, -0.15]", "translate = [1e308, 0.0, -0.15]", "objects[1].translate"),
        ("translate = [0.0, 0.0, -0.15]", "translate = [5e-324, 0.0, -0.15]", None),
        ("fov = 45.0", "fov = 5e-324", "camera.fov"),
        ("scale = 1.4", "scale = 5e-324", "scale"),
        ("scale = 1.4", "scale = 1e308", "scale"),
        ("growth_time = 0.3", "growth_time = 0.3\ndepth = 5e-324", "depth"),
        ("growth_time = 0.3", "growth_time = 0.3\nwidth = 1e308", "width"),
        ("growth_time = 0.3", "growth_time = 0.3\ndepth = 600.0", "depth"),
        ("scale = 1.4", "scale = 1e-8", "scale"),
        ("direction = [0.3, 0.5, -1.0]", "direction = [1e-200, 1e-200, 1e-200]", "lights[0].direction"),
    ],
)
def test_numbers_at_the_edges_of_a_scene(tmp_path: Path, old: str, new: str, field: str | None) -> None:
    scene = tiny_scene(tmp_path)
    scene.write_text(scene.read_text().replace(old, new))
    result = crackle("validate", str(scene), timeout=120)
    assert "Traceback" not in result.stderr, result.stderr
    if field is None:
        assert result.returncode == 0, result.stderr
    else:
        assert result.returncode == 2 and field in result.stderr, result.stderr


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--at", "1e308,0,1"], "magnitude at most 1e+09"),
        (["--scale", "5e-324"], "expected a number from 1e-09"),
        (["--scale", "1e-8"], "the crack is too small to carve"),
    ],
)
def test_numbers_at_the_edges_of_a_carve(tmp_path: Path, extra: list[str], message: str) -> None:
    args = ["carve", str(CUBE), "--template", "stone/branching", "--toward", "1,0,0", "-o", str(tmp_path / "out.ply")]
    if "--at" not in extra:
        args += ["--at", "0,0,1"]
    result = crackle(*args, *extra)
    assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr, result.stderr


def test_a_scene_crack_that_removes_much_of_its_object_is_told(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from pipeline.crack.atlas import Atlas
    from pipeline.scene.loader import load_scene
    from pipeline.stages import sequence
    from pipeline.stages.cache import StageCache
    from pipeline.stages.graph import SceneGraph

    scene = load_scene(TINY, Atlas(ATLAS_ROOT))
    graph = SceneGraph(scene, Atlas(ATLAS_ROOT), StageCache(None))
    shares = graph.removed_shares(graph.objects_at(3))
    assert list(shares) == [1] and 0 < shares[1] < 0.05  # the ice pane's cracks, not the ground
    assert graph.removed_shares(graph.objects_at(0))[1] == pytest.approx(0.0, abs=1e-12)  # not started yet
    monkeypatch.setattr(sequence, "REMOVED_NOTICE_FRACTION", shares[1] / 2)  # as a crack of half the object would
    summary = sequence.render_sequence(scene, RenderRequest((2, 3), tmp_path, "none", backend="fake_backend:FakeRenderer"))
    assert len(summary.notices) == 1 and "objects[1] (ice): at frame 3 its cracks remove" in summary.notices[0]


# --- 6. inputs wrongly refused -------------------------------------------------------------------


def test_a_watertight_stl_loads(tmp_path: Path) -> None:
    import trimesh

    from pipeline.geometry.mesh_files import load_mesh

    bunny = load_mesh(BUNNY).mesh
    trimesh.Trimesh(bunny.vertices, bunny.faces, process=False).export(tmp_path / "bunny.stl")
    loaded = load_mesh(tmp_path / "bunny.stl").mesh
    assert len(loaded.faces) == len(bunny.faces) and len(loaded.vertices) == len(bunny.vertices)


def test_an_obj_with_a_latin1_comment_loads(tmp_path: Path) -> None:
    import trimesh

    from pipeline.geometry.mesh_files import load_mesh

    text = trimesh.creation.box().export(file_type="obj").encode()
    (tmp_path / "box.obj").write_bytes(b"# mod\xe9lis\xe9 par Ren\xe9\n" + text)
    assert len(load_mesh(tmp_path / "box.obj").mesh.faces) == 12


@pytest.mark.parametrize(
    "layout,message",
    [
        ("overlapping", "cross each other"),
        ("nested", "lies inside another shell wound the same way"),
        ("inside_out", "is wound inside out, and lies inside no shell"),
        ("hollow", None),
        ("apart", None),
    ],
)
def test_a_mesh_of_several_shells_must_be_one_solid(tmp_path: Path, layout: str, message: str | None) -> None:
    import trimesh

    from pipeline.errors import MeshError
    from pipeline.geometry.mesh_files import load_mesh

    outer = trimesh.creation.box()
    other = {
        "overlapping": trimesh.creation.box().apply_translation([0.5, 0.3, 0.2]),
        "nested": trimesh.creation.box(extents=[0.5] * 3),
        "hollow": trimesh.creation.box(extents=[0.5] * 3),
        "apart": trimesh.creation.box().apply_translation([3.0, 0.0, 0.0]),
        "inside_out": trimesh.creation.box(extents=[0.5] * 3).apply_translation([3.0, 0.0, 0.0]),
    }[layout]
    if layout in ("hollow", "inside_out"):
        other.invert()  # a cavity: wound inward
    trimesh.util.concatenate([outer, other]).export(tmp_path / "shells.off")
    if message is None:
        from pipeline.geometry.surface import signed_volume

        loaded = load_mesh(tmp_path / "shells.off")
        expected = 1.0 - 0.125 if layout == "hollow" else 2.0
        assert signed_volume(loaded.mesh.vertices, loaded.mesh.faces) == pytest.approx(expected)
    else:
        with pytest.raises(MeshError, match=message):
            load_mesh(tmp_path / "shells.off")
