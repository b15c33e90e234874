"""``crackle edit`` without the browser: the scene document, its history, the session, the worker."""

from __future__ import annotations

import shutil
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT
from helpers.cli import run_crackle

from pipeline.crack.atlas import Atlas
from pipeline.edit.document import EditError, EditHistory, SceneDocument, field_name, ray_text
from pipeline.edit.server import horizontal_fov, look_rotation, pixel_ray, vertical_fov
from pipeline.edit.session import EditSession
from pipeline.edit.worker import LatestWins
from pipeline.scene.model import SceneError
from pipeline.stages.cache import StageCache
from pipeline.stages.graph import SceneGraph, checked_scene

SCENE = Path(__file__).parent / "data" / "scenes" / "edit_ball.toml"


@pytest.fixture
def scene_file(tmp_path: Path) -> Path:
    target = tmp_path / "edit_ball.toml"
    shutil.copy(SCENE, target)
    return target


@pytest.fixture
def session(scene_file: Path, tmp_path: Path) -> EditSession:
    return EditSession(scene_file, Atlas(ATLAS_ROOT), StageCache(tmp_path / "cache"))


# --- the document ----------------------------------------------------------------------------------


def test_a_changed_value_keeps_the_files_comments_and_layout(scene_file: Path) -> None:
    document = SceneDocument.read(scene_file)
    changed = document.with_value(("objects", 1, "cracks", 0, "scale"), 0.3)
    assert changed.value(("objects", 1, "cracks", 0, "scale")) == 0.3
    assert document.value(("objects", 1, "cracks", 0, "scale")) == 0.2  # the old state is untouched
    old_lines, new_lines = document.text.splitlines(), changed.text.splitlines()
    assert len(old_lines) == len(new_lines)
    assert [a for a, b in zip(old_lines, new_lines) if a != b] == ["scale = 0.2"]


def test_a_named_material_becomes_a_table_when_a_field_is_set(scene_file: Path) -> None:
    text = scene_file.read_text().replace('material = { type = "clay", color = [0.7, 0.45, 0.3] }', 'material = "glass"')
    scene_file.write_text(text)
    changed = SceneDocument.read(scene_file).with_value(("objects", 1, "material", "roughness"), 0.1)
    assert changed.value(("objects", 1, "material")) == {"type": "glass", "roughness": 0.1}


def test_float_noise_from_a_drag_is_not_written(scene_file: Path) -> None:
    changed = SceneDocument.read(scene_file).with_value(("objects", 1, "cracks", 0, "depth"), 0.1 + 0.2)
    assert "depth = 0.3\n" in changed.text


def test_a_new_crack_is_a_crack_table_and_can_be_removed(scene_file: Path) -> None:
    document = SceneDocument.read(scene_file)
    added, index = document.with_crack(0, {"template": "stone/branching", "ray": [0, 0, 3, 0, 0, -1]})
    assert index == 0 and "[[objects.cracks]]" in added.text
    assert added.value(("objects", 0, "cracks", 0, "template")) == "stone/branching"
    assert added.without_crack(0, 0).value(("objects", 0, "cracks")) is None
    again, index = added.with_crack(1, {"template": "clay/network", "ray": [0, -3, 0, 0, 1, 0], "scale": None})
    assert index == 1 and "scale" not in again.value(("objects", 1, "cracks", 1))


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.with_value(("objects", 9, "name"), "x"), "objects[9]: there is no such entry"),
        (lambda d: d.with_value(("objects", 1, "name", "x"), 1), "objects[1].name: is a String, not a table"),
        (lambda d: d.with_value(("render", "frames", 5), 1), "render.frames[5]: there is no such entry"),
        (lambda d: d.with_value((), 1), "an edit needs a field"),
        (lambda d: d.with_value(("seed",), float("nan")), "nan is not a finite number"),
        (lambda d: d.with_value(("seed",), object()), "cannot write"),
        (lambda d: d.with_crack(7, {"template": "stone/branching"}), "objects[7]: there is no such object"),
        (lambda d: d.without_crack(0, 0), "objects[0].cracks[0]: there is no such crack"),
    ],
)
def test_an_edit_that_cannot_apply_says_which_field(scene_file: Path, edit, message: str) -> None:
    with pytest.raises(EditError, match=message.replace("[", r"\[").replace("]", r"\]")):
        edit(SceneDocument.read(scene_file))


def test_cracks_written_as_a_plain_value_are_refused_with_a_fix(scene_file: Path) -> None:
    scene_file.write_text(scene_file.read_text().replace('name = "slab"', 'name = "slab"\ncracks = 3'))
    with pytest.raises(EditError, match=r"objects\[0\]\.cracks: is not a list of cracks"):
        SceneDocument.read(scene_file).with_crack(0, {"template": "stone/branching"})


def test_inline_crack_lists_get_an_inline_crack(scene_file: Path) -> None:
    scene_file.write_text(scene_file.read_text().replace('name = "slab"', 'name = "slab"\ncracks = []'))
    added, index = SceneDocument.read(scene_file).with_crack(0, {"template": "stone/branching", "ray": [0, 0, 3, 0, 0, -1]})
    assert index == 0 and "cracks = [{" in added.text


@pytest.mark.parametrize("content, message", [(None, "cannot read the scene"), ("a = [", "not valid TOML")])
def test_a_document_that_cannot_be_read_is_an_edit_error(tmp_path: Path, content, message: str) -> None:
    path = tmp_path / "scene.toml"
    if content is not None:
        path.write_text(content)
    with pytest.raises(EditError, match=message):
        SceneDocument.read(path)


def test_a_ray_needs_a_direction() -> None:
    assert ray_text([1, 2, 3], [0, 0, -2]) == [1.0, 2.0, 3.0, 0.0, 0.0, -1.0]
    with pytest.raises(EditError, match="needs a direction"):
        ray_text([0, 0, 0], [0, 0, 0])


def test_field_names_read_as_crackles_messages() -> None:
    assert field_name(("objects", 1, "cracks", 0, "depth")) == "objects[1].cracks[0].depth"


# --- history ---------------------------------------------------------------------------------------


def test_a_drag_is_one_undo_step_and_a_save_ends_it(scene_file: Path) -> None:
    start = SceneDocument.read(scene_file)
    history = EditHistory.start(start)
    path = ("objects", 1, "cracks", 0, "depth")
    for value in (0.01, 0.02, 0.03):
        history.apply(history.current.with_value(path, value), path)
    assert len(history.states) == 2 and history.unsaved
    history.mark_saved()
    assert not history.unsaved
    history.apply(history.current.with_value(path, 0.04), path)
    assert len(history.states) == 3  # not merged into the saved state
    assert history.undo().value(path) == 0.03
    assert history.undo().value(path) is None
    assert history.undo() is None
    assert history.redo().value(path) == 0.03
    history.apply(history.current.with_value(("seed",), 4), ("seed",))
    assert history.redo() is None  # a new change drops the redo steps


# --- the session -----------------------------------------------------------------------------------


def test_an_invalid_value_is_kept_and_reported_and_the_last_valid_scene_stays(session: EditSession) -> None:
    valid = session.snapshot
    problems = session.change_crack(1, 0, "depth", -1.0)
    assert problems and "objects[1].cracks[0].depth" in problems[0] and "edit_ball.toml:" in problems[0]
    assert session.snapshot is valid and session.crack_field(1, 0, "depth") == -1.0
    with pytest.raises(SceneError):
        session.save()
    assert "depth = -1" not in session.path.read_text()  # nothing written
    assert session.undo() and session.problems == ()


def test_a_crack_index_that_does_not_exist_is_an_edit_error(session: EditSession) -> None:
    with pytest.raises(EditError, match=r"objects\[1\]\.cracks\[4\]: there is no such crack"):
        session.change_crack(1, 4, "depth", 0.1)
    with pytest.raises(EditError, match=r"objects\[5\]: there is no such object"):
        session.change_crack(5, 0, "depth", 0.1)


def test_what_the_session_shows_is_what_a_render_of_the_saved_file_carves(session: EditSession) -> None:
    index, problems = session.add_crack(1, [-2.0, -2.0, 0.3], [1.0, 1.0, -0.1], "clay/network", scale=0.15)
    assert (index, problems) == (1, ())
    session.change_crack(1, 1, "depth", 0.05)
    shown = session.objects_at(session.snapshot, 4)
    views = session.carving_views(session.snapshot, 4)
    assert [(v.object_index, v.crack_index) for v in views] == [(1, 0), (1, 1)] and all(len(v.faces) for v in views)
    session.save()
    saved = checked_scene(session.path, session.atlas, StageCache(None))
    rendered = SceneGraph(saved, session.atlas, StageCache(None)).objects_at(4)
    for a, b in zip(shown, rendered):
        assert np.array_equal(a.surface.vertices, b.surface.vertices) and np.array_equal(a.crack.faces, b.crack.faces)
    assert "# terracotta" in session.path.read_text()


def test_unsaved_changes_are_kept_beside_the_scene_when_the_editor_stops(session: EditSession) -> None:
    assert session.keep_unsaved() is None
    session.set_camera([0.0, -4.0, 1.0], [0.0, 0.0, 0.3], [0.0, 0.0, 1.0], 35.0)
    kept = session.keep_unsaved()
    assert kept == session.path.with_name("edit_ball.unsaved.toml")
    assert "fov = 35.0" in kept.read_text() and "fov = 40.0" in session.path.read_text()
    assert session.redo() is False and session.undo() and not session.unsaved


def test_removing_a_crack(session: EditSession) -> None:
    assert session.remove_crack(1, 0) == ()
    assert session.snapshot.scene.objects[1].cracks == ()


def test_a_scene_that_does_not_validate_cannot_be_opened(scene_file: Path, tmp_path: Path) -> None:
    scene_file.write_text(scene_file.read_text().replace("scale = 0.2", "scale = -0.2"))
    with pytest.raises(SceneError, match=r"edit_ball\.toml:\d+: objects\[1\]\.cracks\[0\]\.scale"):
        EditSession(scene_file, Atlas(ATLAS_ROOT), StageCache(tmp_path / "cache"))


# --- the camera arithmetic -------------------------------------------------------------------------


def test_field_of_view_conversions_round_trip() -> None:
    vertical = vertical_fov(40.0, 64, 36)
    assert horizontal_fov(vertical, 64 / 36) == pytest.approx(40.0)


def test_the_centre_pixel_looks_at_the_target() -> None:
    direction = pixel_ray([0, -3, 1], [0, 0, 1], [0, 0, 1], 0.5, (200, 100), (100, 50))
    assert direction == pytest.approx([0.0, 1.0, 0.0])
    rotation = look_rotation([0, -3, 1], [0, 0, 1], [0, 0, 1])
    assert rotation @ rotation.T == pytest.approx(np.eye(3))


# --- the worker ------------------------------------------------------------------------------------


def test_the_latest_job_wins_and_stale_ones_are_dropped() -> None:
    worker = LatestWins("test")
    started, release = threading.Event(), threading.Event()
    ran: list[int] = []
    stale_seen: list[bool] = []

    def blocking(stale) -> None:
        started.set()
        release.wait(5)
        stale_seen.append(stale())
        ran.append(0)

    worker.submit(blocking)
    assert started.wait(5)
    for value in (1, 2, 3):
        worker.submit(lambda stale, value=value: ran.append(value))
    release.set()
    assert worker.idle(5)
    assert ran == [0, 3] and stale_seen == [True] and worker.dropped == 2
    worker.close()


def test_a_failing_job_is_reported_and_the_worker_goes_on() -> None:
    errors: list[str] = []
    worker = LatestWins("test", errors.append)
    worker.submit(lambda stale: 1 / 0)
    assert worker.idle(5)
    worker.submit(lambda stale: errors.append("next"))
    assert worker.idle(5)
    assert "ZeroDivisionError" in errors[0] and errors[1] == "next"
    worker.close()
    time.sleep(0.01)


# --- the command -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["missing.toml"], "missing.toml: no such scene file"),
        ([str(SCENE), "--port", "70000"], "70000 is not a port number"),
        ([str(SCENE), "--port", "http"], "'http' is not a port number"),
    ],
)
def test_the_edit_command_refuses_what_it_cannot_serve(arguments: list[str], message: str) -> None:
    result = run_crackle("edit", "--no-browser", *arguments, timeout=60)
    assert result.returncode == 2 and message in result.stderr, result.stderr


def stop_the_editor(tmp_path: Path, interrupt: Callable, timeout: float, what: str, ignore_sigint: bool = False) -> None:
    """Serve a copy of the edit scene with ``crackle edit``, ``interrupt(process)`` once it says
    its address, and check that it stops within ``timeout`` seconds saying the scene is saved."""
    import os
    import signal
    import subprocess
    import sys

    scene = tmp_path / "edit_ball.toml"
    shutil.copy(SCENE, scene)
    process = subprocess.Popen(
        [sys.executable, "-m", "pipeline.cli", "edit", "--no-browser", "--no-preview", "--port", "0", str(scene)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "CRACKLE_ATLAS": str(ATLAS_ROOT)},
        preexec_fn=(lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if ignore_sigint else None,
    )
    try:
        line = process.stderr.readline()
        assert "crackle edit:" in line and " at http://127.0.0.1:" in line, line
        interrupt(process)
        try:
            _, rest = process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            _, rest = process.communicate()
            raise AssertionError(f"crackle edit did not stop within {timeout:g} s of {what}; it said: {rest}") from None
    finally:
        process.kill()
    assert process.returncode == 0 and f"{scene} is saved" in rest, rest


def test_the_edit_command_serves_until_interrupted_and_says_what_is_saved(tmp_path: Path) -> None:
    import signal

    # Started with SIGINT ignored, as a background job or a test worker may start it: Ctrl-C
    # must stop it all the same (it hung so under pytest-xdist after some other test).
    stop_the_editor(tmp_path, lambda process: process.send_signal(signal.SIGINT), 60, "Ctrl-C", ignore_sigint=True)


#: ``tgkill`` by machine (Linux): a signal to one thread of another process.
TGKILL = {"x86_64": 234, "aarch64": 131}


def test_ctrl_c_taken_by_another_thread_stops_the_editor(tmp_path: Path) -> None:
    """The kernel hands a process's SIGINT to any of its threads. Sent to one of the server's own
    threads, Ctrl-C stopped the editor only when its main thread woke from an hour's sleep (the
    cause of the hang above, about once in 60 runs); it now stops within a second or so."""
    import ctypes
    import os
    import platform
    import signal

    assert platform.machine() in TGKILL, f"no tgkill number known for {platform.machine()}: add it to TGKILL"

    def to_another_thread(process) -> None:
        assert "template editor" in process.stderr.readline()
        others = sorted(int(tid) for tid in os.listdir(f"/proc/{process.pid}/task") if int(tid) != process.pid)
        assert others, "the editor runs no thread besides its main one"
        libc = ctypes.CDLL(None, use_errno=True)
        assert libc.syscall(TGKILL[platform.machine()], process.pid, others[-1], signal.SIGINT) == 0, ctypes.get_errno()

    stop_the_editor(tmp_path, to_another_thread, 30, "a Ctrl-C taken by another thread")
