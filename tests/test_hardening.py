"""Issue 10: bounded work, clear errors for bad command-line values and outputs, safe files."""

from __future__ import annotations

import functools
import os
import socket
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO
from helpers.cli import run_crackle

from pipeline import atomic
from pipeline.atomic import OutputError, remove_stale_temporaries, write_atomically
from pipeline.scene.loader import MAX_FILM_VALUES, film_problem
from pipeline.validation import INT32_MAX, MAX_FRAME_COUNT, frame_range_problem

CUBE = REPO / "tests" / "data" / "cube.off"


crackle = functools.partial(run_crackle, timeout=300)


CARVE = ["carve", str(CUBE), "--template", "stone/branching", "--at", "0,0,1", "--toward", "1,0,0"]


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--time", "nan"], "argument --time: expected a finite number, got 'nan'"),
        (["--scale", "-1"], "argument --scale: expected a number > 0, got '-1'"),
        (["--scale", "inf"], "argument --scale: expected a number > 0, got 'inf'"),
    ],
)
def test_numbers_the_carve_cannot_take(tmp_path: Path, extra: list[str], message: str) -> None:
    result = crackle(*CARVE, "-o", str(tmp_path / "out.ply"), *extra)
    assert result.returncode == 2 and message in result.stderr
    assert "Traceback" not in result.stderr and not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    "target,message",
    [
        ("{tmp}", "is a folder; give a file name such as"),
        ("{tmp}/a_file/out.ply", "{tmp}/a_file is a file, not a folder"),
        ("/proc/out.ply", "cannot create files in /proc"),
    ],
)
def test_outputs_are_checked_before_any_work(tmp_path: Path, target: str, message: str) -> None:
    target = target.format(tmp=tmp_path)
    if target == str(tmp_path):
        target = str(tmp_path / "cracked.ply")
        (tmp_path / "cracked.ply").mkdir()
    (tmp_path / "a_file").write_text("")
    result = crackle(*CARVE, "-o", target)
    assert result.returncode == 2 and message.format(tmp=tmp_path) in result.stderr, result.stderr
    assert "Traceback" not in result.stderr


def test_carve_makes_the_output_folder(tmp_path: Path) -> None:
    result = crackle(*CARVE, "-o", str(tmp_path / "new" / "deeper" / "out.ply"))
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "new" / "deeper" / "out.ply").stat().st_size > 0


def test_render_and_grow_outputs_are_checked_first(tmp_path: Path) -> None:
    result = crackle("render", str(REPO / "scenes" / "vase.toml"), "--out", "/proc/vase")
    assert result.returncode == 2 and "--out /proc/vase: cannot create files in /proc" in result.stderr
    result = crackle(
        "grow",
        str(CUBE),
        "--template",
        "stone/branching",
        "--at",
        "0,0,1",
        "--toward",
        "1,0,0",
        "--frames",
        "0-2",
        "--fps",
        "24",
        "-o",
        "/proc/frames",
    )
    assert result.returncode == 2 and "-o /proc/frames: cannot create files in /proc" in result.stderr


@pytest.mark.parametrize(
    "first,last,message",
    [
        (0, 10**12, "frame numbers must be at most 2147483647"),
        (0, MAX_FRAME_COUNT, "1,000,001 frames is more than one render takes"),
    ],
)
def test_frame_ranges_beyond_what_a_render_takes(first: int, last: int, message: str) -> None:
    assert message in frame_range_problem(first, last)
    assert frame_range_problem(0, MAX_FRAME_COUNT - 1) is None and frame_range_problem(INT32_MAX, INT32_MAX) is None


def test_frame_ranges_on_the_command_line(tmp_path: Path) -> None:
    result = crackle("render", str(REPO / "scenes" / "vase.toml"), "--frames", f"0-{10**12}", "--out", str(tmp_path))
    assert result.returncode == 2 and "frame numbers must be at most 2147483647" in result.stderr


def test_films_beyond_what_the_renderer_allocates(tmp_path: Path) -> None:
    all_layers = ["albedo", "N", "depth", "crack"]
    assert "more than the renderer can allocate" in film_problem(16384, 16384, all_layers)
    assert film_problem(4096, 4096, all_layers) is None
    assert 16384 * 16384 * 5 > MAX_FILM_VALUES  # even the beauty alone at the largest size
    result = crackle("render", str(REPO / "scenes" / "vase.toml"), "--resolution", "16384x16384", "--out", str(tmp_path))
    assert result.returncode == 2 and "--resolution: 16384 x 16384 pixels with 13 channels" in result.stderr
    scene = tmp_path / "huge.toml"
    scene.write_text(
        (REPO / "tests" / "data" / "bad_scenes" / "anchor_off_mesh.toml")
        .read_text()
        .replace("resolution = [16, 12]", "resolution = [16384, 16384]")
        .replace('mesh = "../cube.off"', f'mesh = "{CUBE}"')
    )
    result = crackle("validate", str(scene))
    assert result.returncode == 2 and "render.resolution: 16384 x 16384 pixels" in result.stderr


# --- files -----------------------------------------------------------------------------------------


def test_files_honour_the_umask(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        write_atomically(tmp_path / "a.txt", "x")
        os.umask(0o077)
        write_atomically(tmp_path / "b.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o644
    assert stat.S_IMODE((tmp_path / "b.txt").stat().st_mode) == 0o600


def test_temporaries_of_killed_writers_are_removed_and_live_ones_kept(tmp_path: Path) -> None:
    host = socket.gethostname().replace(".", "_")
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True).stdout.strip()
    stale = tmp_path / f"{atomic.PREFIX}{host}.{dead}.vase.0001.abcd1234.exr"
    live = tmp_path / f"{atomic.PREFIX}{host}.{os.getppid()}.vase.0002.abcd1234.exr"
    other_host = tmp_path / f"{atomic.PREFIX}elsewhere.{dead}.vase.0003.abcd1234.exr"
    for path in (stale, live, other_host):
        path.write_bytes(b"")
    write_atomically(tmp_path / "vase.0004.exr", b"frame")
    assert not stale.exists() and live.exists() and other_host.exists()
    assert remove_stale_temporaries(tmp_path) == []
    assert (tmp_path / "vase.0004.exr").read_bytes() == b"frame"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(atomic.PREFIX) and str(os.getpid()) in p.name]


def test_a_write_that_fails_names_the_file_and_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def full(self: Path, data: bytes) -> int:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "write_bytes", full)
    with pytest.raises(OutputError, match=r"out.txt: cannot write: No space left on device"):
        write_atomically(tmp_path / "out.txt", "x")
    monkeypatch.undo()
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(OutputError, match="cannot write"):
        write_atomically(Path("/proc/crackle-test/out.txt"), "x")


def test_a_full_disk_stops_a_sequence_at_the_frame(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from pipeline.stages import sequence

    written = []

    def write(path: Path, layers: dict, attributes: dict) -> Path:
        if "0002" in path.name:
            raise OutputError(f"{path}: cannot write: No space left on device")
        written.append(path)
        return path

    monkeypatch.setattr(sequence, "write_exr", write)
    writer = sequence.FrameWriter()
    submitted = 0
    with pytest.raises(OutputError, match="0002.exr: cannot write: No space left on device"):
        for frame in range(1, 10):
            writer.submit(frame, tmp_path / f"f.{frame:04d}.exr", {"beauty": np.zeros((1, 1, 4))}, {})
            submitted += 1
    assert submitted <= 3  # stopped within a frame of the failure, not after all nine
    writer.close()  # the failure was raised once; the writes queued after it finish
    assert writer.written[0] == 1 and 2 not in writer.written
