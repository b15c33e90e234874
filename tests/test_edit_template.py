"""The template editor: drafts (control nodes, arcs, a profile curve, steps), their recipes, saving
into an atlas, and the page driven in headless chromium."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ATLAS_ROOT
from hypothesis import given
from hypothesis import strategies as st

from pipeline.crack.atlas import Atlas, read_recipes
from pipeline.crack.synthesis import recipe_profile, synthesize
from pipeline.edit.document import EditError
from pipeline.edit.template_draft import TemplateDraft, ground_point
from pipeline.errors import SynthesisError


@pytest.fixture
def own_atlas(tmp_path: Path) -> Atlas:
    shutil.copytree(ATLAS_ROOT, tmp_path / "atlas")
    return Atlas(tmp_path / "atlas")


def test_a_draft_is_a_coarse_recipe_that_synthesizes_a_template() -> None:
    draft = TemplateDraft.for_material("glass")
    recipe = draft.recipe()
    assert recipe["generator"] == "coarse" and recipe["parameters"]["edges"] == [[0, 1], [1, 2], [1, 3]]
    template = draft.template()
    assert template.material == "glass" and template.pattern.node_count > len(draft.points)  # perturbed: finer
    assert synthesize(recipe).pattern.positions.tobytes() == template.pattern.positions.tobytes()


def test_nodes_are_added_moved_joined_and_deleted_with_renumbered_arcs() -> None:
    draft = TemplateDraft().with_point((0.2, 0.7), connect_to=0)
    assert draft.points[-1] == (0.2, 0.7) and draft.edges[-1] == (0, 4)
    draft = draft.connected(2, 4)  # closes a cycle
    assert draft.template().pattern.has_cycles
    draft = draft.moved(4, (0.1, 0.8)).without_point(3)
    assert draft.points[3] == (0.1, 0.8) and (0, 3) in draft.edges and (2, 3) in draft.edges
    assert draft.disconnected(2, 3).edges == ((0, 1), (1, 2), (0, 3))


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda d: d.without_point(0), "node 0 is the root"),
        (lambda d: d.moved(9, (0, 0)), "node 9: no such node"),
        (lambda d: d.connected(1, 1), "an arc needs two nodes"),
        (lambda d: d.connected(0, 1), "nodes 0 and 1 are already joined"),
        (lambda d: d.disconnected(0, 3), "nodes 0 and 3 are not joined"),
        (lambda d: d.with_point((1, 1), 7), "node 7: no such node"),
        (lambda d: d.with_profile_point(5, (0, 0)), "profile point 5: no such point"),
        (lambda d: d.with_step("twist"), "known steps are perturb and smooth"),
        (lambda d: TemplateDraft.for_material("cheese"), "unknown material 'cheese'"),
    ],
)
def test_an_edit_that_cannot_apply_says_why(edit, message: str) -> None:
    with pytest.raises(EditError, match=message):
        edit(TemplateDraft())


def test_a_node_not_joined_to_the_root_is_a_synthesis_problem() -> None:
    with pytest.raises(SynthesisError, match="not connected"):
        TemplateDraft().with_point((0.5, 0.5), connect_to=None).template()


def test_steps_take_parameters_and_fall_back_to_the_materials() -> None:
    draft = TemplateDraft().with_step("perturb", jaggedness=0.3).with_step("smooth", iterations=None)
    assert draft.steps == ({"op": "perturb", "segment_length": 0.05, "jaggedness": 0.3}, {"op": "smooth"})
    assert draft.without_step("perturb").with_step("perturb").steps[-1] == {"op": "perturb"}


def test_a_recipe_profile_may_be_a_curve_of_its_own() -> None:
    curve = recipe_profile({"points": [[-0.02, 0.0], [0.0, 0.05], [0.02, 0.0]], "closed": False})
    assert curve.depth == pytest.approx(0.05)
    assert recipe_profile("undercut").closed is False


@pytest.mark.parametrize(
    "value, message",
    [
        ({"points": [[0, 0], [0, 0]]}, "profile.points"),
        ({"points": [[0, 0], [1, 0]], "colour": 1}, "unknown field"),
        ("round", "unknown profile 'round'"),
        (3, "unknown profile 3"),
    ],
)
def test_a_bad_recipe_profile_is_named(value, message: str) -> None:
    with pytest.raises(SynthesisError, match=message):
        recipe_profile(value)


def test_saving_writes_the_template_and_its_recipe_keeping_the_recipe_files_comments(own_atlas: Atlas) -> None:
    recipes = own_atlas.root / "recipes.toml"
    before = recipes.read_text()
    draft = TemplateDraft(name="mine").with_profile_point(1, (0.0, 0.04))
    template_path, recipe_path = draft.save(own_atlas)
    assert template_path == own_atlas.root / "stone" / "mine.toml" and recipe_path == recipes
    after = recipes.read_text()
    assert after.startswith(before.rstrip("\n")) and '\n\n[[template]]\nname = "mine"' in after
    loaded = own_atlas.load("stone/mine")
    assert loaded.pattern.positions.tobytes() == draft.template().pattern.positions.tobytes()
    rebuilt = synthesize(next(r for r in read_recipes(recipes) if r["name"] == "mine"))
    assert rebuilt.pattern.positions.tobytes() == loaded.pattern.positions.tobytes()
    # Saving again replaces the recipe instead of adding a second one.
    draft.moved(2, (1.1, 0.1)).save(own_atlas)
    assert [r["name"] for r in read_recipes(recipes)].count("mine") == 1


def test_a_draft_is_saved_into_an_atlas_without_recipes_too(tmp_path: Path) -> None:
    atlas = Atlas(tmp_path / "empty")
    (tmp_path / "empty").mkdir()
    TemplateDraft(name="first").save(atlas)
    assert [r["name"] for r in read_recipes(tmp_path / "empty" / "recipes.toml")] == ["first"]


def test_a_recipes_file_that_is_not_a_list_is_refused(tmp_path: Path) -> None:
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "recipes.toml").write_text('template = "nothing"\n')
    with pytest.raises(EditError, match="must be a list of"):
        TemplateDraft().save(Atlas(tmp_path / "bad"))


@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(0.5, 9), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, -0.05))
def test_a_click_meets_the_ground_where_its_ray_does(x, y, z, dx, dy, dz) -> None:
    point = ground_point((x, y, z), (dx, dy, dz))
    assert point is not None
    t = -z / dz
    assert point == pytest.approx((x + t * dx, y + t * dy))


def test_a_click_away_from_the_ground_meets_nothing() -> None:
    assert ground_point((0, 0, 1), (1, 0, 0)) is None
    assert ground_point((0, 0, 1), (0, 0, 1)) is None


@pytest.mark.slow
def test_the_template_page_adds_a_node_where_the_ground_is_clicked(tmp_path: Path, own_atlas: Atlas) -> None:
    from test_edit_browser import SCENE, free_port, wait_for

    from pipeline.edit.server import pixel_ray
    from pipeline.edit.session import EditSession
    from pipeline.edit.template_page import TemplatePage
    from pipeline.stages.cache import StageCache

    chromium = shutil.which("chromium")
    assert chromium, "chromium is not installed: bash .ci/setup installs Debian's chromium package"
    from playwright.sync_api import sync_playwright

    scene = tmp_path / "edit_ball.toml"
    shutil.copy(SCENE, scene)
    used: list[str] = []
    page_server = TemplatePage(
        EditSession(scene, own_atlas, StageCache(tmp_path / "cache")), "127.0.0.1", free_port(), used.append
    )
    try:
        assert page_server.shown.wait(60)
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(
                executable_path=chromium,
                args=["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"],
            )
            page = browser.new_page(viewport={"width": 900, "height": 600})
            page.goto(f"http://127.0.0.1:{page_server.server.get_port()}")
            page.wait_for_selector("canvas", timeout=60_000)
            wait_for(lambda: len(page_server.server.get_clients()) == 1, what="the page to connect")
            client = next(iter(page_server.server.get_clients().values()))
            wait_for(lambda: client.camera.image_width == 900, what="the page's camera")
            time.sleep(3)
            page.get_by_label("click adds a node").check()
            wait_for(lambda: page_server.mode == "add", what="the adding mode")
            pixel = (250, 420)  # below the software-WebGL notice
            page.mouse.click(*pixel)
            wait_for(lambda: len(page_server.draft.points) == 5, what="the new node")
            camera = client.camera
            direction = pixel_ray(camera.position, camera.look_at, camera.up_direction, camera.fov, (900, 600), pixel)
            expected = ground_point(tuple(camera.position), tuple(direction))
            footprint = float(camera.position[2]) * 2 * np.tan(camera.fov / 2) / 600
            assert np.hypot(*(np.array(page_server.draft.points[-1]) - expected)) <= 1.5 * footprint
            assert page_server.draft.edges[-1] == (0, 4)  # joined to the selected node (the root)
            wait_for(lambda: page_server.shown.is_set() and page_server.synthesized is not None, what="the synthesis")
            page.get_by_text("use on the selected crack").click()
            wait_for(lambda: used == ["stone/drawn"], what="the saved template")
            assert (own_atlas.root / "stone" / "drawn.toml").is_file()
            page.screenshot(path=str(tmp_path / "template.png"))
            browser.close()
    finally:
        page_server.close()
