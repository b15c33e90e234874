"""``crackle edit``'s page: the scene in a browser (viser), cracks placed by clicking, shaped with
sliders, grown with a timeline, previewed with Mitsuba.

The page is a view of an :class:`~pipeline.edit.session.EditSession`; every control changes the
session (the scene file's document) and asks for new geometry. Geometry and previews run on two
:class:`~pipeline.edit.worker.LatestWins` workers, so a drag never blocks the page: changes
coalesce, the latest wins, stale results are dropped. A change first shows each crack's carving
volume (translucent red), then the carved object.

Materials are approximated for the browser (three.js standard material): a glass or ice object is
a translucent tint, an opaque one its colour (a texture's base colour); the preview render is the
real look.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.edit.document import EditError
from pipeline.edit.session import EditSession, Snapshot, preview_picture
from pipeline.edit.worker import LatestWins
from pipeline.errors import CrackleError
from pipeline.scene.model import Material, Scene

#: Samples per pixel of the preview's passes: each shown as soon as it is done, while nothing changes.
PREVIEW_STEPS = (4, 16, 64)

#: The preview's size (pixels): the issue's 480x270.
PREVIEW_RESOLUTION = (480, 270)

#: The page asks before a tab with unsaved changes closes. viser runs no script of ours, but it
#: renders HTML as given, and an image that fails to load runs its ``onerror``: the handler asks
#: whenever the status line reads "unsaved changes" (the server keeps the state either way).
UNLOAD_GUARD = (
    '<img alt="" style="display:none" src="data:," onerror="if(!window.crackleGuard){window.crackleGuard=1;'
    "window.addEventListener('beforeunload',function(e){if(document.body.innerText.indexOf('unsaved changes')>=0)"
    "{e.preventDefault();e.returnValue='';}});}\">"
)

#: Templates offered for a new crack before the user picks one.
DEFAULT_TEMPLATE = "stone/branching"


def vertical_fov(horizontal_degrees: float, width: int, height: int) -> float:
    """The vertical field of view (radians) of a horizontal one (degrees) at ``width x height``."""
    return 2.0 * math.atan(math.tan(math.radians(horizontal_degrees) / 2.0) * height / width)


def horizontal_fov(vertical_radians: float, aspect: float) -> float:
    """The horizontal field of view (degrees) of a vertical one (radians) at ``aspect`` = w / h."""
    return math.degrees(2.0 * math.atan(math.tan(vertical_radians / 2.0) * aspect))


def look_rotation(origin: Sequence[float], target: Sequence[float], up: Sequence[float]) -> np.ndarray:
    """``(3, 3)`` camera-to-world rotation, OpenCV axes (x right, y down, z forward)."""
    forward = np.asarray(target, float) - np.asarray(origin, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(up, float))
    if np.linalg.norm(right) < 1e-9:
        right = np.cross(forward, [1.0, 0.0, 0.0] if abs(forward[0]) < 0.9 else [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward], axis=1)


def pixel_ray(
    position: Sequence[float],
    look_at: Sequence[float],
    up: Sequence[float],
    fov: float,
    size: tuple[int, int],
    pixel: tuple[float, float],
) -> np.ndarray:
    """The world direction ``(3,)`` through ``pixel`` (x, y from the top left) of a pinhole at
    ``position`` looking at ``look_at``, vertical field of view ``fov`` (radians), ``size`` (w, h)."""
    rotation = look_rotation(position, look_at, up)
    width, height = size
    half = math.tan(fov / 2.0)
    x = (2.0 * pixel[0] / width - 1.0) * half * width / height
    y = (2.0 * pixel[1] / height - 1.0) * half
    direction = rotation @ np.array([x, y, 1.0])
    return direction / np.linalg.norm(direction)


def browser_colour(material: Material) -> tuple[tuple[int, int, int], float | None]:
    """An RGB colour (0-255) and an opacity (None: opaque) that stand for ``material`` in the page."""
    if material.type in ("glass", "ice"):
        tint = material.tint or ((0.85, 0.93, 1.0) if material.type == "glass" else (0.8, 0.9, 1.0))
        return tuple(int(255 * min(1.0, 0.35 + 0.65 * c)) for c in tint), 0.35
    colour = material.texture.color if material.texture is not None and hasattr(material.texture, "color") else material.color
    return tuple(int(255 * min(1.0, max(0.0, c)) ** (1 / 2.2)) for c in colour), None


@dataclass
class PageState:
    """What the page shows besides the scene file (mutable: the server's own)."""

    frame: int
    selected: tuple[int, int] | None = None
    placing: bool = False
    template: str = DEFAULT_TEMPLATE
    geometry_seconds: dict[str, float] = field(default_factory=dict)
    last_error: str = ""


class Editor:
    """The editor's web server.

    Args:
        session: the scene being edited.
        host, port: where to serve (127.0.0.1 unless asked: the page can change files).
        variant: the Mitsuba variant of previews (None: previews are off).
    """

    def __init__(
        self,
        session: EditSession,
        host: str = "127.0.0.1",
        port: int = 8080,
        variant: str | None = None,
        preview_resolution: tuple[int, int] = PREVIEW_RESOLUTION,
        template_editor: bool = True,
    ) -> None:
        import viser

        self.viser = viser
        self.session = session
        self.variant = variant
        self.host = host
        self.preview_resolution = preview_resolution
        scene = session.snapshot.scene
        self.state = PageState(frame=scene.render.frames[0])
        cracks = self._cracks(scene)
        self.state.selected = cracks[0] if cracks else None
        self.server = viser.ViserServer(host=host, port=port, label="crackle edit", verbose=False)
        self.server.scene.set_up_direction("+z")
        self.geometry_worker = LatestWins("crackle-edit-geometry", self._job_failed)
        self.preview_worker = LatestWins("crackle-edit-preview", self._job_failed)
        self.picture_worker = LatestWins("crackle-edit-picture", self._job_failed)
        self._pictures: dict[str, np.ndarray] = {}
        self._lock = threading.RLock()
        self._handles: dict[str, Any] = {}
        self._sizes: dict[int, float] = {}
        self._quiet = False
        #: The geometry last shown: snapshot version and frame (tests wait on it).
        self.shown: tuple[int, int] | None = None
        self.shown_event = threading.Event()
        self.preview_shown: tuple[int, int] | None = None
        #: The objects last drawn (what the page shows; the render's frame geometry).
        self.last_objects: list = []
        self.template_page = None
        if template_editor:
            from pipeline.edit.template_page import TemplatePage

            # The template editor is a page of its own on the next port (viser serves one scene per server).
            self.template_page = TemplatePage(session, host, self.server.get_port() + 1, use=self.use_template)
        self._build_gui()
        self.server.on_client_connect(self._client_connected)
        self.request_geometry()

    # --- the page's controls ------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        scene = self.session.snapshot.scene
        gui.add_markdown(f"**crackle edit** · `{self.session.path.name}`")
        if self.template_page is not None:
            gui.add_markdown(f"[template editor]({self.template_url()}) (a second page)")
        self.status = gui.add_markdown("")
        gui.add_html(UNLOAD_GUARD)
        with gui.add_folder("Crack"):
            self.crack_choice = gui.add_dropdown("crack", self._crack_labels(scene) or ("(none)",))
            self.crack_choice.on_update(lambda _: self._select_from_dropdown())
            keys = tuple(self.session.atlas.keys()) or (DEFAULT_TEMPLATE,)
            self.template_choice = gui.add_dropdown(
                "template",
                keys,
                initial_value=DEFAULT_TEMPLATE if DEFAULT_TEMPLATE in keys else keys[0],
                hint="the selected crack's; with 'click adds a crack' ticked, the next crack's",
            )
            self.template_choice.on_update(lambda _: self._template_changed())
            self.template_picture = gui.add_image(np.full((62, 130, 3), 255, np.uint8), label="the template")
            self.place_toggle = gui.add_checkbox("click adds a crack", False, hint="then click on an object")
            self.place_toggle.on_update(lambda _: setattr(self.state, "placing", bool(self.place_toggle.value)))
            size = self._object_size(scene)
            self.sliders = {
                "scale": gui.add_slider(
                    "scale", 0.0, 2.0 * size, size / 500, 0.0, hint="world units per pattern unit; 0: default"
                ),
                "depth": gui.add_slider("depth", 0.0, 0.25 * size, size / 2000, 0.0, hint="deepest section; 0: the template's"),
                "width": gui.add_slider("width", 0.0, 0.1 * size, size / 4000, 0.0, hint="widest section; 0: the template's"),
            }
            self.numbers = {
                "seed": gui.add_number("seed", -1, min=-1, step=1, hint="re-synthesize the template; -1: its own"),
                "start_time": gui.add_number("start_time", 0.0, step=0.1, hint="seconds"),
                "duration": gui.add_number("duration", 1.0, min=0.01, step=0.1, hint="seconds to the farthest node"),
            }
            self.carrier = gui.add_checkbox("carrier", False, hint="map on a smooth carrier (bumpy meshes)")
            self.toward = gui.add_vector3("toward", (1.0, 0.0, 0.0), step=0.05, hint="or turn the handle at the anchor")
            for name, handle in {**self.sliders, **self.numbers}.items():
                handle.on_update(lambda _, name=name: self._field_changed(name))
            self.carrier.on_update(lambda _: self._field_changed("carrier"))
            self.toward.on_update(lambda _: self._field_changed("toward"))
            gui.add_button("remove this crack").on_click(lambda _: self._remove_crack())
        with gui.add_folder("Subtree", expand_by_default=False):
            self.edit_node = gui.add_number("node", 1, min=0, step=1, hint="a pattern node: it and everything beyond it")
            self.edit_delay = gui.add_number("delay", 0.0, step=0.05, hint="seconds later (negative: earlier)")
            self.edit_growth = gui.add_number("growth_scale", 1.0, min=0.01, step=0.1, hint="how much slower it grows")
            gui.add_button("apply to the subtree").on_click(lambda _: self.edit_subtree())
        with gui.add_folder("Time"):
            first, last = scene.render.frames
            self.timeline = gui.add_slider("frame", first, max(last, first + 1), 1, first, disabled=last == first)
            self.timeline.on_update(lambda _: self._frame_changed())
        with gui.add_folder("Materials"):
            self.material_sliders = {
                ("material", "roughness"): gui.add_slider("roughness", 0.0, 1.0, 0.01, 0.0),
                ("material", "ior"): gui.add_slider("ior", 1.0, 2.5, 0.01, 1.5),
                ("crack_material", "roughness"): gui.add_slider("crack roughness", 0.0, 1.0, 0.01, 0.0),
            }
            self.frosted = gui.add_checkbox("frosted crack walls", False)
            for key, handle in self.material_sliders.items():
                handle.on_update(lambda _, key=key: self._material_changed(key, self.material_sliders[key].value))
            self.frosted.on_update(lambda _: self._material_changed(("crack_material", "frosted"), bool(self.frosted.value)))
        with gui.add_folder("Preview"):
            self.preview_image = gui.add_image(np.zeros((self.preview_resolution[1], self.preview_resolution[0], 3), np.uint8))
            self.preview_note = gui.add_markdown("" if self.variant else "previews are off (no renderer)")
            gui.add_button("render the scene camera").on_click(lambda _: self.request_preview(None))
            gui.add_button("render this view").on_click(lambda event: self.request_preview(event.client))
            gui.add_button("set the scene camera from this view").on_click(lambda event: self._camera_from_view(event.client))
        with gui.add_folder("File"):
            gui.add_button("save").on_click(lambda _: self.save())
            gui.add_button("undo").on_click(lambda _: self._history(self.session.undo))
            gui.add_button("redo").on_click(lambda _: self._history(self.session.redo))
        self._refresh_controls()
        self._show_template_picture(str(self.template_choice.value))

    def _cracks(self, scene: Scene) -> list[tuple[int, int]]:
        return [(i, k) for i, spec in enumerate(scene.objects) for k in range(len(spec.cracks))]

    def _crack_labels(self, scene: Scene) -> tuple[str, ...]:
        return tuple(
            f"objects[{i}].cracks[{k}] ({scene.objects[i].name}, {scene.objects[i].cracks[k].template or 'file'})"
            for i, k in self._cracks(scene)
        )

    def _object_size(self, scene: Scene) -> float:
        """The selected object's size (world units): the sliders' and handles' scale."""
        selected = self.state.selected
        index = selected[0] if selected else next((i for i, o in enumerate(scene.objects) if o.cracks), 0)
        if index not in self._sizes:
            try:
                mesh = self.session.graph(self.session.snapshot).mesh(index)
                self._sizes[index] = float(mesh.scale * scene.objects[index].scale)
            except (CrackleError, IndexError):
                self._sizes[index] = 1.0
        return self._sizes[index]

    def _refresh_controls(self) -> None:
        """Controls show the selected crack's fields (without sending changes back)."""
        with self._lock:
            self._quiet = True
            try:
                scene = self.session.snapshot.scene
                cracks = self._cracks(scene)
                labels = self._crack_labels(scene) or ("(none)",)
                self.crack_choice.options = labels
                if self.state.selected is not None and self.state.selected in cracks:
                    i, k = self.state.selected
                    self.crack_choice.value = labels[cracks.index((i, k))]
                    read = self.session.crack_field
                    for name, handle in self.sliders.items():
                        handle.value = float(read(i, k, name, 0.0) or 0.0)
                    self.numbers["seed"].value = int(read(i, k, "seed", -1))
                    self.numbers["start_time"].value = float(read(i, k, "start_time", 0.0))
                    self.numbers["duration"].value = float(read(i, k, "duration", 1.0))
                    self.carrier.value = bool(read(i, k, "carrier", False))
                    toward = read(i, k, "toward", None)
                    if toward:
                        self.toward.value = tuple(float(v) for v in toward)
                    template = read(i, k, "template", None)
                    if template in self.template_choice.options:
                        self.template_choice.value = template
                    material, crack_material = scene.objects[i].material, scene.objects[i].crack_material
                    self.material_sliders[("material", "roughness")].value = float(material.roughness or 0.0)
                    self.material_sliders[("material", "ior")].value = float(material.ior or 1.5)
                    self.material_sliders[("crack_material", "roughness")].value = float(crack_material.roughness or 0.0)
                    self.frosted.value = bool(getattr(crack_material, "frosted", False))
                lines = []
                if self.session.problems:
                    lines.append(
                        "**problems** (the page shows the last valid state):\n\n"
                        + "\n".join(f"- `{p}`" for p in self.session.problems)
                    )
                if self.state.last_error:
                    lines.append(f"**{self.state.last_error}**")
                seconds = self.state.geometry_seconds
                if seconds:
                    lines.append(" · ".join(f"{k} {v:.2f} s" for k, v in seconds.items()))
                lines.append("unsaved changes" if self.session.unsaved else "saved")
                self.status.content = "\n\n".join(lines)
            finally:
                self._quiet = False

    # --- changes ------------------------------------------------------------------------------

    def _field_changed(self, name: str) -> None:
        if self._quiet or self.state.selected is None:
            return
        i, k = self.state.selected
        handle = self.sliders.get(name) or self.numbers.get(name)
        value: Any
        if name == "carrier":
            value = bool(self.carrier.value) or None
        elif name == "toward":
            value = [float(v) for v in self.toward.value]
            if not any(value):
                return
        elif name == "seed":
            value = int(handle.value) if int(handle.value) >= 0 else None
        elif name in self.sliders:
            value = float(handle.value) if float(handle.value) > 0 else None
        else:
            value = float(handle.value)
        self.change(("objects", i, "cracks", k, name), value)

    def edit_subtree(self) -> None:
        """Delay or slow the selected crack's subtree from ``node`` (the scene's ``edits``)."""
        if self.state.selected is None:
            return
        i, k = self.state.selected
        node = int(self.edit_node.value)
        edits = [e for e in self.session.crack_field(i, k, "edits", []) or [] if e.get("node") != node]
        entry = {"node": node, "delay": float(self.edit_delay.value), "growth_scale": float(self.edit_growth.value)}
        if entry["delay"] != 0.0 or entry["growth_scale"] != 1.0:
            edits.append(entry)
        self.change(("objects", i, "cracks", k, "edits"), edits or None)

    def _show_template_picture(self, key: str) -> None:
        """The template's picture (its pattern and profiles, as ``crackle atlas show`` draws them)."""

        def draw(stale) -> None:
            if key not in self._pictures:
                import imageio.v3 as iio

                from pipeline.crack.drawing import template_png

                try:
                    template = self.session.templates(key, None, None)
                except CrackleError:
                    return
                self._pictures[key] = iio.imread(template_png(template, dpi=24))[..., :3]
            if not stale():
                self.template_picture.image = self._pictures[key]

        self.picture_worker.submit(draw)

    def _template_changed(self) -> None:
        self.state.template = str(self.template_choice.value)
        self._show_template_picture(self.state.template)
        if self._quiet or self.state.selected is None or self.state.placing:
            return
        i, k = self.state.selected
        self.change(("objects", i, "cracks", k, "template"), self.state.template)

    def _material_changed(self, key: tuple[str, str], value: Any) -> None:
        if self._quiet or self.state.selected is None:
            return
        i, _ = self.state.selected
        self.change(("objects", i, key[0], key[1]), value)

    def change(self, path: tuple, value: Any) -> tuple[str, ...]:
        """Set a field of the scene file and show the result (see :meth:`EditSession.change`)."""
        try:
            problems = self.session.change(path, value)
        except CrackleError as error:
            self.state.last_error = "; ".join(error.problems)
            self._refresh_controls()
            return error.problems
        self.state.last_error = ""
        self._after_change()
        return problems

    def place_crack(self, object_index: int, origin: Sequence[float], direction: Sequence[float]) -> tuple[str, ...]:
        """Add a crack where the ray hits object ``object_index`` (a click), with the chosen template."""
        try:
            # ``toward`` follows from the click (across its ray); the handle then turns it.
            index, problems = self.session.add_crack(object_index, origin, direction, self.state.template)
        except CrackleError as error:
            self.state.last_error = "; ".join(error.problems)
            self._refresh_controls()
            return error.problems
        if not problems:
            self.state.selected = (object_index, index)
        self.state.placing = False
        self.place_toggle.value = False
        self.state.last_error = ""
        self._after_change()
        return problems

    def _remove_crack(self) -> None:
        if self.state.selected is None:
            return
        i, k = self.state.selected
        try:
            self.session.remove_crack(i, k)
        except EditError as error:
            self.state.last_error = "; ".join(error.problems)
        cracks = self._cracks(self.session.snapshot.scene)
        self.state.selected = cracks[0] if cracks else None
        self._after_change()

    def _select_from_dropdown(self) -> None:
        if self._quiet:
            return
        scene = self.session.snapshot.scene
        labels = self._crack_labels(scene)
        if self.crack_choice.value in labels:
            self.state.selected = self._cracks(scene)[labels.index(self.crack_choice.value)]
            self._refresh_controls()
            self.request_geometry()

    def _frame_changed(self) -> None:
        if self._quiet:
            return
        self.state.frame = int(self.timeline.value)
        self.request_geometry()

    def _history(self, step) -> None:
        if step():
            cracks = self._cracks(self.session.snapshot.scene)
            if self.state.selected not in cracks:
                self.state.selected = cracks[0] if cracks else None
            self._after_change()

    def _after_change(self) -> None:
        self._refresh_controls()
        self.request_geometry()

    def save(self) -> bool:
        try:
            path = self.session.save()
        except CrackleError as error:
            self.state.last_error = "not saved: " + "; ".join(error.problems)
            self._refresh_controls()
            return False
        self.state.last_error = ""
        self._refresh_controls()
        self.server.gui.add_notification("saved", f"wrote {path}", auto_close_seconds=3.0)
        return True

    def _camera_from_view(self, client) -> None:
        if client is None:
            return
        camera = client.camera
        fov = horizontal_fov(camera.fov, camera.aspect)
        self.session.set_camera(camera.position.tolist(), camera.look_at.tolist(), camera.up_direction.tolist(), fov)
        self._after_change()

    def _job_failed(self, text: str) -> None:
        self.state.last_error = "internal error: " + text.strip().splitlines()[-1]
        self._refresh_controls()

    # --- geometry ------------------------------------------------------------------------------

    def request_geometry(self) -> None:
        """Show the current state's carving volumes, then its carved objects (on the worker)."""
        snapshot, frame = self.session.snapshot, self.state.frame
        self.shown_event.clear()
        self.geometry_worker.submit(lambda stale: self._show_geometry(snapshot, frame, stale))

    def _show_geometry(self, snapshot: Snapshot, frame: int, stale) -> None:
        started = time.perf_counter()
        seconds: dict[str, float] = {}
        try:
            views = self.session.carving_views(snapshot, frame)
            seconds["carving volume"] = time.perf_counter() - started
            if stale():
                return
            self._draw_volumes(views, snapshot)
            objects = self.session.objects_at(snapshot, frame)
            seconds["carved mesh"] = time.perf_counter() - started
            if stale():
                return
        except CrackleError as error:
            self.state.last_error = "; ".join(error.problems)
            self._refresh_controls()
            self.shown = (snapshot.version, frame)
            self.shown_event.set()
            return
        self._draw_objects(objects, snapshot)
        self.last_objects = objects
        self._remove_volumes()
        self.state.geometry_seconds = seconds
        self.state.last_error = ""
        self.shown = (snapshot.version, frame)
        self._refresh_controls()
        self.shown_event.set()
        if self.variant and self.preview_shown is not None:
            self.request_preview(None)
        # While nothing else is asked for, the other frames: the timeline then reads them.
        self.session.prefetch(snapshot, frame, stale)

    def _draw_volumes(self, views, snapshot: Snapshot) -> None:
        scene = self.server.scene
        for view in views:
            name = f"/volumes/{view.object_index}_{view.crack_index}"
            if len(view.faces):
                self._handles[name] = scene.add_mesh_simple(name, view.vertices, view.faces, color=(230, 60, 40), opacity=0.5)
            anchor_name = f"/anchors/{view.object_index}_{view.crack_index}"
            size = 0.01 * self._object_size(snapshot.scene)
            self._handles[anchor_name] = scene.add_icosphere(anchor_name, radius=size, color=(255, 200, 0), position=view.anchor)
            if self.state.selected == (view.object_index, view.crack_index):
                self._handle_at(view.anchor, snapshot)

    def _handle_at(self, anchor: np.ndarray, snapshot: Snapshot) -> None:
        """The turning handle at the selected crack's anchor: its x axis is ``toward``."""
        toward = np.asarray(self.toward.value, float)
        if not np.any(toward):
            toward = np.array([1.0, 0.0, 0.0])
        x = toward / np.linalg.norm(toward)
        helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
        y = np.cross(helper, x)
        y /= np.linalg.norm(y)
        rotation = np.stack([x, y, np.cross(x, y)], axis=1)
        wxyz = self.viser.transforms.SO3.from_matrix(rotation).wxyz
        name = "/toward"
        if name not in self._handles:
            handle = self.server.scene.add_transform_controls(
                name,
                scale=0.15 * self._object_size(snapshot.scene),
                disable_axes=True,
                disable_sliders=True,
                position=anchor,
                wxyz=wxyz,
            )

            @handle.on_update
            def _(_event) -> None:
                matrix = self.viser.transforms.SO3(np.asarray(handle.wxyz)).as_matrix()
                self._quiet = True
                try:
                    self.toward.value = tuple(float(v) for v in np.round(matrix[:, 0], 6))
                finally:
                    self._quiet = False
                self._field_changed("toward")

            self._handles[name] = handle
        else:
            self._handles[name].position = anchor

    def _remove_volumes(self) -> None:
        for name in [n for n in self._handles if n.startswith("/volumes/")]:
            self._handles.pop(name).remove()

    def _draw_objects(self, objects, snapshot: Snapshot) -> None:
        scene = self.server.scene
        for index, (spec, posed) in enumerate(zip(snapshot.scene.objects, objects)):
            colour, opacity = browser_colour(spec.material)
            name = f"/objects/{index}/surface"
            handle = scene.add_mesh_simple(
                name, posed.surface.vertices, posed.surface.faces, color=colour, opacity=opacity, side="double"
            )
            handle.on_click(lambda event, index=index: self._clicked(index, event))
            self._handles[name] = handle
            crack_name = f"/objects/{index}/crack"
            if len(posed.crack.faces):
                crack_colour, crack_opacity = browser_colour(spec.crack_material)
                if crack_opacity is not None:
                    crack_colour, crack_opacity = (250, 250, 255), 0.8  # glass walls read as bright planes
                else:
                    crack_colour = tuple(int(0.45 * c) for c in crack_colour)
                self._handles[crack_name] = scene.add_mesh_simple(
                    crack_name, posed.crack.vertices, posed.crack.faces, color=crack_colour, opacity=crack_opacity, side="double"
                )
            elif crack_name in self._handles:
                self._handles.pop(crack_name).remove()
        self._camera_frustum(snapshot.scene)

    def _camera_frustum(self, scene: Scene) -> None:
        key = scene.camera.at(scene.frame_time(self.state.frame))
        width, height = scene.render.resolution
        rotation = look_rotation(key.origin, key.target, key.up)
        self._handles["/camera"] = self.server.scene.add_camera_frustum(
            "/camera",
            fov=vertical_fov(scene.camera.fov, width, height),
            aspect=width / height,
            scale=0.1 * self._object_size(scene),
            wxyz=self.viser.transforms.SO3.from_matrix(rotation).wxyz,
            position=key.origin,
            color=(40, 40, 40),
            thickness=1.5,
            thickness_units="screen",
        )

    def _clicked(self, index: int, event) -> None:
        if not self.state.placing:
            cracks = [c for c in self._cracks(self.session.snapshot.scene) if c[0] == index]
            if cracks and (self.state.selected is None or self.state.selected[0] != index):
                self.state.selected = cracks[0]
                self._refresh_controls()
            return
        self.place_crack(index, event.ray_origin, event.ray_direction)

    def _client_connected(self, client) -> None:
        """A new tab looks through the scene camera."""
        scene = self.session.snapshot.scene
        key = scene.camera.at(scene.frame_time(self.state.frame))
        width, height = scene.render.resolution
        with client.atomic():
            client.camera.up_direction = key.up
            client.camera.position = key.origin
            client.camera.look_at = key.target
            client.camera.fov = vertical_fov(scene.camera.fov, width, height)

    # --- previews ------------------------------------------------------------------------------

    def request_preview(self, client) -> None:
        """Render the scene camera (``client`` None) or the client's view, then refine it."""
        if not self.variant:
            return
        camera = None
        if client is not None:
            view = client.camera
            camera = (
                view.position.tolist(),
                view.look_at.tolist(),
                view.up_direction.tolist(),
                horizontal_fov(view.fov, self.preview_resolution[0] / self.preview_resolution[1]),
            )
        snapshot, frame = self.session.snapshot, self.state.frame
        self.preview_worker.submit(lambda stale: self._render_preview(snapshot, frame, camera, stale))

    def _render_preview(self, snapshot: Snapshot, frame: int, camera, stale) -> None:
        for spp in PREVIEW_STEPS:
            if stale():
                return
            try:
                picture = preview_picture(self.session, snapshot, frame, self.variant, self.preview_resolution, spp, camera)
            except CrackleError as error:
                self.preview_note.content = "preview failed: " + "; ".join(error.problems)
                return
            if stale():
                return
            self.preview_image.image = picture.pixels
            self.preview_note.content = f"{spp} spp, {picture.seconds:.1f} s"
            self.preview_shown = (snapshot.version, spp)

    def template_url(self) -> str:
        host = self.host if self.host not in ("0.0.0.0", "::") else "127.0.0.1"
        return f"http://{host}:{self.template_page.server.get_port()}" if self.template_page else ""

    def use_template(self, key: str) -> None:
        """Offer ``key`` (a template just saved into the atlas) and put it on the selected crack."""
        options = tuple(self.session.atlas.keys())
        self._quiet = True
        try:
            self.template_choice.options = options
            self.template_choice.value = key
        finally:
            self._quiet = False
        self.state.template = key
        if self.state.selected is not None:
            i, k = self.state.selected
            self.change(("objects", i, "cracks", k, "template"), key)

    def close(self) -> None:
        self.geometry_worker.close()
        self.preview_worker.close()
        self.picture_worker.close()
        if self.template_page is not None:
            self.template_page.close()
        self.server.stop()
