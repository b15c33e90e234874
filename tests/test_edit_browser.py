"""``crackle edit`` driven in a real browser: Debian's chromium (headless, software WebGL) through
playwright. Clicks, sliders, the timeline, saving and screenshots, as a user does them."""

from __future__ import annotations

import hashlib
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT

from pipeline.crack.atlas import Atlas
from pipeline.edit.server import Editor, pixel_ray
from pipeline.edit.session import EditSession
from pipeline.geometry.object_frame import apply_transform
from pipeline.geometry.skeleton import anchor_by_ray
from pipeline.stages.cache import StageCache
from pipeline.stages.graph import SceneGraph, checked_scene

SCENE = Path(__file__).parent / "data" / "scenes" / "edit_ball.toml"
VIEWPORT = (1000, 600)

pytestmark = pytest.mark.slow


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def wait_for(condition, timeout: float = 60.0, what: str = "the page") -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def geometry_hash(objects) -> str:
    digest = hashlib.sha256()
    for posed in objects:
        for part in (posed.surface, posed.crack):
            digest.update(part.vertices.tobytes() + part.faces.tobytes())
    return digest.hexdigest()


def field_input(page, label: str):
    """The text input of the GUI row labelled ``label`` (viser does not tie its labels to them)."""
    found = page.evaluate(
        """(name) => {
            const label = [...document.querySelectorAll('label')].find(l => l.textContent.trim() === name);
            let row = label;
            for (let i = 0; i < 5 && row; i++) {
                row = row.parentElement;
                const input = row && row.querySelector('input[type=text]');
                if (input) { input.setAttribute('data-test-field', name); return true; }
            }
            return false;
        }""",
        label,
    )
    assert found, f"the page has no field labelled {label!r}"
    return page.locator(f"[data-test-field='{label}']")


@pytest.fixture
def browser():
    chromium = shutil.which("chromium")
    assert chromium, "chromium is not installed: bash .ci/setup installs Debian's chromium package"
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(
            executable_path=chromium,
            args=["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"],
        )
        yield launched
        launched.close()


@pytest.fixture
def editor(tmp_path: Path, variant: str):
    scene = tmp_path / "edit_ball.toml"
    shutil.copy(SCENE, scene)
    session = EditSession(scene, Atlas(ATLAS_ROOT), StageCache(tmp_path / "cache"))
    server = Editor(session, port=free_port(), variant=variant, preview_resolution=(96, 54))
    assert server.shown_event.wait(120), "the editor never showed the scene's geometry"
    yield server
    server.close()


def test_a_user_places_shapes_scrubs_previews_and_saves_a_crack(editor: Editor, browser, tmp_path: Path) -> None:
    session = editor.session
    page = browser.new_page(viewport={"width": VIEWPORT[0], "height": VIEWPORT[1]})
    page.goto(f"http://127.0.0.1:{editor.server.get_port()}")
    page.wait_for_selector("canvas", timeout=60_000)
    wait_for(lambda: len(editor.server.get_clients()) == 1, what="the page to connect")
    client = next(iter(editor.server.get_clients().values()))
    wait_for(lambda: client.camera.image_width == VIEWPORT[0], what="the page's camera")
    time.sleep(4)  # software WebGL: let the first frames draw
    before = tmp_path / "before.png"
    page.screenshot(path=str(before))

    # Click on the ball (left of centre, where no crack is) with "click adds a crack" on.
    page.get_by_label("click adds a crack").check()
    wait_for(lambda: editor.state.placing, what="the placing mode")
    pixel = (430, 380)
    version = session.snapshot.version
    page.mouse.click(*pixel)
    wait_for(lambda: len(session.snapshot.scene.objects[1].cracks) == 2, what="the clicked crack")
    assert session.snapshot.version > version and session.unsaved
    assert session.snapshot.scene.objects[1].cracks[1].template == "stone/branching"

    # The anchor is the surface point under that pixel, through the page's own camera.
    camera = client.camera
    direction = pixel_ray(
        camera.position, camera.look_at, camera.up_direction, camera.fov, (camera.image_width, camera.image_height), pixel
    )
    graph = SceneGraph(session.snapshot.scene, session.atlas, session.cache)
    to_world = session.snapshot.scene.objects[1].to_world()
    to_object = np.linalg.inv(to_world)
    ball = graph.mesh(1)
    hit = anchor_by_ray(ball, apply_transform(to_object, camera.position[None])[0], to_object[:3, :3] @ direction)
    expected = apply_transform(to_world, hit.position(ball)[None])[0]
    anchor = session.crack_anchor(session.snapshot, 1, 1)
    footprint = float(np.linalg.norm(expected - camera.position)) * 2 * np.tan(camera.fov / 2) / camera.image_height
    assert np.linalg.norm(anchor - expected) <= 1.5 * footprint, (anchor, expected, footprint)

    wait_for(lambda: editor.shown is not None and editor.shown[0] == session.snapshot.version, what="the new crack's geometry")
    time.sleep(3)
    after = tmp_path / "after.png"
    page.screenshot(path=str(after))
    import imageio.v3 as iio

    first, second = iio.imread(before).astype(float), iio.imread(after).astype(float)
    x, y = pixel
    near = np.abs(first[y - 40 : y + 40, x - 40 : x + 40] - second[y - 40 : y + 40, x - 40 : x + 40]).mean()
    assert near > 5.0, f"the page looks the same where the crack was placed (mean difference {near:.2f})"

    # A slider (the depth field beside it) changes the carved geometry.
    shown_before = geometry_hash(editor.last_objects)
    depth = field_input(page, "depth")
    depth.fill("0.08")
    depth.press("Enter")
    wait_for(lambda: session.crack_field(1, 1, "depth") == pytest.approx(0.08), what="the depth to reach the scene")
    wait_for(lambda: editor.shown is not None and editor.shown[0] == session.snapshot.version, what="the deeper crack")
    assert geometry_hash(editor.last_objects) != shown_before

    # The timeline: frame 1 shows the crack as grown then, the render's own frame geometry.
    frame = field_input(page, "frame")
    frame.fill("1")
    frame.press("Enter")
    wait_for(lambda: editor.shown == (session.snapshot.version, 1), what="frame 1")
    rendered = SceneGraph(session.snapshot.scene, session.atlas, StageCache(None)).objects_at(1)
    assert geometry_hash(editor.last_objects) == geometry_hash(rendered)

    # A preview of the scene camera arrives in the page.
    page.get_by_text("render the scene camera").click()
    wait_for(lambda: editor.preview_shown is not None, timeout=180, what="the preview")

    # Closing the tab now would ask first (unsaved changes); after the save it would not.
    closing = (
        "() => { const e = new Event('beforeunload', {cancelable: true}); window.dispatchEvent(e); return e.defaultPrevented; }"
    )
    assert page.evaluate(closing) is True

    # Save: the file validates as crackle validate checks it and keeps its comments.
    page.get_by_text("save", exact=True).click()
    wait_for(lambda: not session.unsaved, what="the save")
    wait_for(lambda: page.evaluate(closing) is False, what="the page to know it is saved")
    text = session.path.read_text()
    assert "# terracotta" in text and "# the right of the ball, seen from the camera" in text
    saved = checked_scene(session.path, session.atlas, StageCache(None), geometry=True)
    assert len(saved.objects[1].cracks) == 2 and saved.objects[1].cracks[1].depth == pytest.approx(0.08)


def test_the_page_shows_the_templates_picture_and_edits_a_subtree(editor: Editor) -> None:
    session = editor.session
    assert editor.picture_worker.idle(60)
    picture = editor.template_picture.image
    assert picture.shape[2] == 3 and picture.shape[1] > 200 and picture.std() > 10  # a drawing, not the blank
    editor.edit_node.value, editor.edit_delay.value, editor.edit_growth.value = 3, 0.25, 2.0
    editor.edit_subtree()
    assert session.crack_field(1, 0, "edits") == [{"node": 3, "delay": 0.25, "growth_scale": 2.0}]
    assert session.problems == () and session.snapshot.scene.objects[1].cracks[0].edits
    editor.edit_delay.value, editor.edit_growth.value = 0.0, 1.0
    editor.edit_subtree()  # no change left: the edit goes
    assert session.crack_field(1, 0, "edits") is None
