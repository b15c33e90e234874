"""The template editor's page (paper, Section 2.3: "a few control points" and "some control profile
curves", perturbed or smoothed by material), served beside the scene page by ``crackle edit``.

Seen from above: the control nodes (the root red, the selected one yellow) and arcs in grey, the
synthesized pattern over them in orange, and to the left the profile curve (drawn ten times its
size, the surface a green line) with its control points: click one, then drag its handle. Click
the ground with "click adds a node" to add a node joined to the selected one; drag the selected
node's handle to move it; "click joins nodes" joins the selected node to the next one clicked
(closing a cycle when both are reached already). The material, seed and the perturb and smooth
steps are controls; every change re-synthesizes the template on a
:class:`~pipeline.edit.worker.LatestWins` worker. "save to the atlas" writes the template and its
recipe (:meth:`TemplateDraft.save`); "use on the selected crack" then sets the scene page's
selected crack to it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from pipeline.crack.profile import ProfileCurve
from pipeline.crack.synthesis import MATERIAL_STYLES
from pipeline.edit.session import EditSession
from pipeline.edit.template_draft import TemplateDraft, ground_point
from pipeline.edit.worker import LatestWins
from pipeline.errors import CrackleError

#: Where the profile curve is drawn (pattern units) and how much larger than the pattern's units.
PROFILE_ORIGIN = np.array([-1.4, 0.0, 0.0])
PROFILE_SCALE = 10.0


class TemplatePage:
    """The template editor's web server.

    Args:
        session: the scene being edited (its atlas receives saved templates).
        host, port: where to serve.
        use: called with a saved template's key to put it on the scene page's selected crack.
    """

    def __init__(self, session: EditSession, host: str, port: int, use: Callable[[str], Any] | None = None) -> None:
        import viser

        self.viser = viser
        self.session = session
        self.use = use
        self.draft = TemplateDraft.for_material("stone")
        self.undo_stack: list[TemplateDraft] = []
        self.selected = 0
        self.selected_profile_point: int | None = None
        self.mode = "select"
        self.problems: tuple[str, ...] = ()
        self.synthesized = None
        self.saved_key: str | None = None
        self._quiet = False
        self._lock = threading.RLock()
        self._handles: dict[str, Any] = {}
        self.shown = threading.Event()
        self.server = viser.ViserServer(host=host, port=port, label="crackle edit: template", verbose=False)
        self.server.scene.set_up_direction("+z")
        self.worker = LatestWins("crackle-edit-template", self._failed)
        self._build_gui()
        self.server.on_client_connect(self._connected)
        self.server.scene.on_click()(self._ground_clicked)
        self.redraw()

    # --- controls ---------------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.add_markdown("**crackle edit · template editor**")
        self.status = gui.add_markdown("")
        self.name = gui.add_text("name", self.draft.name, hint="saved as <material>/<name> in the atlas")
        self.material = gui.add_dropdown("material", tuple(MATERIAL_STYLES), initial_value=self.draft.material)
        self.seed = gui.add_number("seed", self.draft.seed, min=0, step=1)
        self.adding = gui.add_checkbox("click adds a node", False, hint="joined to the selected node")
        self.joining = gui.add_checkbox("click joins nodes", False, hint="the selected node to the one clicked")
        with gui.add_folder("steps"):
            self.perturb = gui.add_checkbox("perturb", True)
            self.segment = gui.add_slider("segment length", 0.01, 0.3, 0.005, 0.05)
            self.jaggedness = gui.add_slider("jaggedness", 0.0, 0.5, 0.01, float(MATERIAL_STYLES["stone"].jaggedness))
            self.smooth = gui.add_checkbox("smooth", True)
            self.iterations = gui.add_slider("iterations", 0, 8, 1, int(MATERIAL_STYLES["stone"].smooth_iterations))
        gui.add_button("delete the selected node").on_click(lambda _: self.edit(lambda d: d.without_point(self.selected)))
        gui.add_button("undo").on_click(lambda _: self.undo())
        gui.add_button("save to the atlas").on_click(lambda _: self.save())
        gui.add_button("use on the selected crack").on_click(lambda _: self.use_saved())
        self.name.on_update(lambda _: self._settings_changed())
        self.material.on_update(lambda _: self._material_changed())
        self.seed.on_update(lambda _: self._settings_changed())
        for handle in (self.perturb, self.segment, self.jaggedness, self.smooth, self.iterations):
            handle.on_update(lambda _: self._settings_changed())
        self.adding.on_update(lambda _: self._mode("add" if self.adding.value else "select"))
        self.joining.on_update(lambda _: self._mode("join" if self.joining.value else "select"))

    def _mode(self, mode: str) -> None:
        if self._quiet:
            return
        self.mode = mode
        self._quiet = True
        try:
            self.adding.value = mode == "add"
            self.joining.value = mode == "join"
        finally:
            self._quiet = False

    def _material_changed(self) -> None:
        if self._quiet:
            return
        material = str(self.material.value)
        profile = MATERIAL_STYLES[material].profile
        style = MATERIAL_STYLES[material]
        self._quiet = True
        try:
            self.jaggedness.value = float(style.jaggedness)
            self.iterations.value = int(style.smooth_iterations)
        finally:
            self._quiet = False
        self.edit(
            lambda d: d.__class__(
                d.name, material, d.points, d.edges, tuple(map(tuple, profile.points.tolist())), profile.closed, d.steps, d.seed
            )
        )

    def _settings_changed(self) -> None:
        if self._quiet:
            return

        def change(draft: TemplateDraft) -> TemplateDraft:
            from dataclasses import replace

            draft = replace(draft, name=str(self.name.value).strip() or "drawn", seed=int(self.seed.value))
            draft = draft.without_step("perturb").without_step("smooth")
            if self.perturb.value:
                draft = draft.with_step(
                    "perturb", segment_length=float(self.segment.value), jaggedness=float(self.jaggedness.value)
                )
            if self.smooth.value:
                draft = draft.with_step("smooth", iterations=int(self.iterations.value))
            return draft

        self.edit(change)

    # --- edits ------------------------------------------------------------------------------------

    def edit(self, change: Callable[[TemplateDraft], TemplateDraft], step: bool = True) -> bool:
        """Apply ``change`` to the draft (an :class:`EditError` is shown, the draft kept);
        ``step=False`` continues the last undo step (a drag in progress)."""
        with self._lock:
            try:
                draft = change(self.draft)
            except CrackleError as error:
                self.problems = error.problems
                self._show_status()
                return False
            if step or not self.undo_stack:
                self.undo_stack.append(self.draft)
            self.draft = draft
            self.selected = min(self.selected, len(draft.points) - 1)
        self.redraw()
        return True

    def undo(self) -> None:
        with self._lock:
            if self.undo_stack:
                self.draft = self.undo_stack.pop()
                self.selected = min(self.selected, len(self.draft.points) - 1)
        self.redraw()

    def add_node(self, position: tuple[float, float]) -> bool:
        """A node at ``position`` (pattern units), joined to the selected node, then selected."""
        if self.edit(lambda d: d.with_point(position, self.selected)):
            self.selected = len(self.draft.points) - 1
            self.redraw()
            return True
        return False

    def node_clicked(self, node: int) -> None:
        if self.mode == "join" and node != self.selected:
            if self.edit(lambda d: d.connected(self.selected, node)):
                self._mode("select")
            return
        self.selected = node
        self.redraw()

    def _ground_clicked(self, event) -> None:
        if self.mode != "add":
            return
        point = ground_point(tuple(event.ray_origin), tuple(event.ray_direction))
        near_profile = point is not None and abs(point[0] - PROFILE_ORIGIN[0]) < 0.7 and abs(point[1] - PROFILE_ORIGIN[1]) < 0.4
        if point is not None and not near_profile:
            self.add_node(point)

    def save(self) -> str | None:
        """Save the draft into the session's atlas; returns its key (None: not saved, see the status)."""
        try:
            template_path, recipes = self.draft.save(self.session.atlas)
        except CrackleError as error:
            self.problems = ("not saved: " + "; ".join(error.problems),)
            self._show_status()
            return None
        self.saved_key = f"{self.draft.material}/{self.draft.name}"
        self.problems = (f"saved {self.saved_key}: {template_path} and {recipes}",)
        self._show_status()
        return self.saved_key

    def use_saved(self) -> None:
        key = self.saved_key or self.save()
        if key is not None and self.use is not None:
            self.use(key)

    # --- drawing ----------------------------------------------------------------------------------

    def redraw(self) -> None:
        """Draw the control pattern now; synthesize and draw the result on the worker."""
        with self._lock:  # viser calls back from a thread pool: one redraw at a time
            draft = self.draft
            self._draw_controls(draft)
        self.shown.clear()
        self.worker.submit(lambda stale: self._synthesize(draft, stale))

    def _synthesize(self, draft: TemplateDraft, stale) -> None:
        try:
            template = draft.template()
        except CrackleError as error:
            if not stale():
                self.problems = error.problems
                self.synthesized = None
                self._show_status()
                self.shown.set()
            return
        if stale():
            return
        self.synthesized = template
        self.problems = ()
        pattern = template.pattern
        positions = np.column_stack([pattern.positions, np.zeros(len(pattern.positions))])
        segments = np.array([[positions[a.tail], positions[a.head]] for a in pattern.arcs])
        self._handles["/result"] = self.server.scene.add_line_segments(
            "/result", segments, colors=(240, 120, 20), thickness=2.5, thickness_units="screen"
        )
        self._show_status()
        self.shown.set()

    def _draw_controls(self, draft: TemplateDraft) -> None:
        scene = self.server.scene
        for name in [n for n in self._handles if n.startswith("/nodes/") or n.startswith("/profile/")]:
            handle = self._handles.pop(name, None)
            if handle is not None:
                handle.remove()
        points = np.array([[x, y, 0.0] for x, y in draft.points])
        for node, position in enumerate(points):
            colour = (230, 40, 40) if node == 0 else (250, 200, 0) if node == self.selected else (60, 110, 220)
            handle = scene.add_icosphere(f"/nodes/{node}", radius=0.03, color=colour, position=position)
            handle.on_click(lambda _event, node=node: self.node_clicked(node))
            self._handles[f"/nodes/{node}"] = handle
        if draft.edges:
            segments = np.array([[points[a], points[b]] for a, b in draft.edges])
            self._handles["/nodes/arcs"] = scene.add_line_segments(
                "/nodes/arcs", segments, colors=(150, 150, 150), thickness=1.5, thickness_units="screen"
            )
        self._node_handle(points[self.selected])
        profile = np.array(draft.profile)
        curve_points = profile
        try:
            curve_points = ProfileCurve(profile, draft.closed).polyline()
        except CrackleError:
            pass
        drawn = PROFILE_ORIGIN + PROFILE_SCALE * np.column_stack(
            [curve_points[:, 0], -curve_points[:, 1], np.zeros(len(curve_points))]
        )
        loop = np.vstack([drawn, drawn[:1]]) if draft.closed else drawn
        self._handles["/profile/curve"] = scene.add_line_segments(
            "/profile/curve",
            np.stack([loop[:-1], loop[1:]], axis=1),
            colors=(20, 20, 20),
            thickness=2.0,
            thickness_units="screen",
        )
        surface = PROFILE_ORIGIN + np.array([[-0.6, 0.0, 0.0], [0.6, 0.0, 0.0]])
        self._handles["/profile/surface"] = scene.add_line_segments(
            "/profile/surface", surface[None], colors=(120, 170, 120), thickness=1.0, thickness_units="screen"
        )
        for index, (u, v) in enumerate(profile):
            position = PROFILE_ORIGIN + PROFILE_SCALE * np.array([u, -v, 0.0])
            handle = scene.add_icosphere(f"/profile/{index}", radius=0.02, color=(20, 160, 90), position=position)
            handle.on_click(lambda _event, index=index: self._profile_point_clicked(index))
            self._handles[f"/profile/{index}"] = handle
        if self.selected_profile_point is not None and self.selected_profile_point < len(profile):
            u, v = profile[self.selected_profile_point]
            self._profile_handle(PROFILE_ORIGIN + PROFILE_SCALE * np.array([u, -v, 0.0]))

    def _node_handle(self, position: np.ndarray) -> None:
        self._plane_handle("/handles/node", 0.25, position, lambda x, y: lambda d: d.moved(self.selected, (x, y)))

    def _profile_point_clicked(self, index: int) -> None:
        self.selected_profile_point = index
        self.redraw()

    def _profile_handle(self, position: np.ndarray) -> None:
        def change(x: float, y: float):
            index = self.selected_profile_point
            if index is None:
                return None
            u, v = x - PROFILE_ORIGIN[0], y - PROFILE_ORIGIN[1]
            return lambda d: d.with_profile_point(index, (u / PROFILE_SCALE, -v / PROFILE_SCALE))

        self._plane_handle("/handles/profile", 0.2, position, change)

    def _plane_handle(self, name: str, scale: float, position: np.ndarray, change) -> None:
        """A handle that moves in the plane; ``change(x, y)`` gives the draft edit of a position
        (None: nothing to edit). Live while dragging (the worker keeps only the latest synthesis),
        one undo step per drag."""
        if name in self._handles:
            self._handles[name].position = position
            return
        handle = self.server.scene.add_transform_controls(
            name, scale=scale, active_axes=(True, True, False), disable_rotations=True, position=position
        )

        @handle.on_update
        def _(event) -> None:
            x, y, _z = (float(v) for v in handle.position)
            edit = change(x, y)
            if edit is not None:
                self.edit(edit, step=getattr(event, "phase", "start") == "start")

        self._handles[name] = handle

    def _show_status(self) -> None:
        lines = [f"{len(self.draft.points)} control nodes, {len(self.draft.edges)} arcs"]
        if self.synthesized is not None:
            pattern = self.synthesized.pattern
            lines.append(f"synthesized: {pattern.node_count} nodes, {pattern.arc_count} arcs")
        lines += [f"`{p}`" for p in self.problems]
        self.status.content = "\n\n".join(lines)

    def _failed(self, text: str) -> None:
        self.problems = ("internal error: " + text.strip().splitlines()[-1],)
        self._show_status()

    def _connected(self, client) -> None:
        with client.atomic():
            client.camera.up_direction = (0.0, 1.0, 0.0)
            client.camera.position = (0.3, 0.0, 3.0)
            client.camera.look_at = (0.3, 0.0, 0.0)  # right of centre: the panel covers the right

    def close(self) -> None:
        self.worker.close()
        self.server.stop()
