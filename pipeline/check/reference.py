"""Reference sets: frames blessed as right, with where they came from (issue 12, part 2).

A reference set is a folder of EXR frames and ``provenance.json``: the scene's name and the hash
of its file, the content hashes of every file it reads (meshes, templates, environment maps,
textures: from the stage graph's keys), the settings the frames were rendered with (frames,
resolution, spp, denoiser), the variant, sampler and renderer the headers record, crackle's and the
libraries' versions, and the date. ``check`` renders the same frames at the same settings and
compares them with :func:`pipeline.check.diff.diff`.

Default folder: ``<scene folder>/references/<scene name>/`` (the shipped scenes' sets are in the
repository, small: a few frames at a reduced size).

A set is written whole or not at all: ``bless`` renders into a staging folder beside the set and
swaps it in (:func:`pipeline.atomic.replacing_folder`), so a killed bless leaves the old set as it
was and a set never mixes frames of two blessings. Its provenance records each frame's render key
and SHA-256, and the settings resolved to numbers (frames, resolution, spp, denoiser, variant,
seed); ``check`` refuses a set whose frames disagree with it, and the bless command it prints
reproduces those settings.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import OpenEXR

from pipeline import __version__
from pipeline.atomic import PREFIX, replacing_folder, write_atomically
from pipeline.check.diff import DiffReport, Thresholds, diff
from pipeline.crack.atlas import Atlas
from pipeline.errors import CrackleError
from pipeline.render.exr import read_exr
from pipeline.scene.model import Scene
from pipeline.stages.cache import StageCache
from pipeline.stages.graph import GEOMETRY_LIBRARIES, RENDER_LIBRARIES, SceneGraph, library_versions
from pipeline.stages.request import RenderRequest
from pipeline.stages.sequence import output_path, render_key_settings, render_sequence

PROVENANCE = "provenance.json"
FORMAT = "crackle.reference"


class ReferenceSetError(CrackleError):
    """A reference set is missing or unreadable."""


@dataclass(frozen=True)
class ReferenceSettings:
    """How a reference set's frames are rendered (None: the scene's own setting)."""

    frames: tuple[int, int]
    resolution: tuple[int, int] | None = None
    spp: int | None = None
    denoise: bool | None = None
    variant: str | None = None
    seed: int | None = None

    def resolved(self, scene: Scene) -> ReferenceSettings:
        """Every setting as a value: the scene's where this one has None (the variant stays as given)."""
        return dataclasses.replace(
            self,
            resolution=tuple(self.resolution or scene.render.resolution),
            spp=int(self.spp or scene.render.spp),
            denoise=scene.render.denoise if self.denoise is None else bool(self.denoise),
            seed=scene.seed if self.seed is None else int(self.seed),
        )

    def request(self, out_dir: Path, variant: str) -> RenderRequest:
        """The render of these settings' frames into ``out_dir``: every frame, with its noise
        (``variance``), so that a comparison can tell noise from change."""
        return RenderRequest(
            tuple(self.frames), Path(out_dir), variant, self.resolution, self.spp, self.denoise, force=True, variance=True
        )

    def or_else(self, other: ReferenceSettings) -> ReferenceSettings:
        """These settings, with ``other``'s where these have none (None, or no frames)."""
        return ReferenceSettings(
            self.frames or other.frames,
            self.resolution or other.resolution,
            self.spp or other.spp,
            other.denoise if self.denoise is None else self.denoise,
            self.variant or other.variant,
            other.seed if self.seed is None else self.seed,
        )


def default_reference_folder(scene: Scene) -> Path:
    return Path(scene.path).parent / "references" / scene.name


def bless_command(scene: Scene, folder: Path, settings: ReferenceSettings | None = None) -> str:
    """The command that blesses ``folder`` again with ``settings`` (the set's own, from its
    provenance): the same frames, size, samples, variant and seed, not the scene's defaults."""
    command = f"crackle reference bless {scene.path} --reference {folder}"
    if settings is None:
        return command
    first, last = settings.frames
    command += f" --frames {first}-{last}"
    if settings.resolution:
        command += f" --resolution {settings.resolution[0]}x{settings.resolution[1]}"
    if settings.spp:
        command += f" --spp {settings.spp}"
    if settings.variant:
        command += f" --variant {settings.variant}"
    if settings.seed is not None:
        command += f" --seed {settings.seed}"
    if settings.denoise is not None and settings.denoise != scene.render.denoise:
        command += " --denoise" if settings.denoise else " --no-denoise"
    return command


def _file_digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def bless(
    scene: Scene, folder: Path, settings: ReferenceSettings, variant: str, atlas: Atlas, cache: StageCache | None = None
) -> dict[str, Any]:
    """Render ``settings.frames`` of ``scene`` into a new set and swap it in for ``folder``'s
    whole (files of the old set that are not frames, a README, are carried over); returns its
    provenance. A failure or a kill leaves the old set as it was.

    Raises:
        OutputError: the set cannot be written.
    """
    folder = Path(folder)
    settings = dataclasses.replace(settings.resolved(scene), variant=variant)
    rendered_scene = dataclasses.replace(scene, seed=settings.seed)
    with replacing_folder(folder) as staging:
        summary = render_sequence(rendered_scene, settings.request(staging, variant), atlas, cache)
        if folder.is_dir():
            for kept in folder.iterdir():
                if kept.name == PROVENANCE or kept.suffix.lower() == ".exr" or kept.name.startswith(PREFIX):
                    continue
                if kept.is_dir():
                    shutil.copytree(kept, staging / kept.name, symlinks=True)
                else:
                    shutil.copy2(kept, staging / kept.name, follow_symlinks=False)
        graph = SceneGraph(rendered_scene, atlas, StageCache(None))
        key_settings = render_key_settings(variant, settings.resolution, settings.spp, settings.denoise, variance=True)
        inputs = {
            f"objects[{index}]": {
                "mesh": graph.mesh_key(index),
                "cracks": [graph.mapping_key(index, k) for k in range(len(spec.cracks))],
            }
            for index, spec in enumerate(scene.objects)
        }
        _, header = read_exr(summary.paths[0])
        numbers = range(settings.frames[0], settings.frames[1] + 1)
        provenance = {
            "format": FORMAT,
            "version": 2,
            "scene": scene.name,
            "scene_file_sha256": hashlib.sha256(Path(scene.path).read_bytes()).hexdigest(),
            "inputs": inputs,
            "render_keys": {str(n): graph.render_key(n, key_settings) for n in numbers},
            "frames_sha256": {str(n): _file_digest(output_path(rendered_scene, staging, n)) for n in numbers},
            "settings": {
                "frames": list(settings.frames),
                "resolution": list(settings.resolution),
                "spp": settings.spp,
                "denoise": settings.denoise,
                "variant": variant,
                "seed": settings.seed,
            },
            "recorded": {
                key: header.get(key) for key in ("variant", "sampler", "spp", "renderer", "denoiser", "integrator", "variance")
            },
            "software": {"crackle": __version__, **library_versions(GEOMETRY_LIBRARIES + RENDER_LIBRARIES)},
            "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        write_atomically(staging / PROVENANCE, json.dumps(provenance, indent=1, sort_keys=True) + "\n")
    return provenance


def verify_set(scene: Scene, folder: Path, provenance: dict[str, Any], frames: tuple[int, int]) -> None:
    """Check that the set's frames are the ones its provenance records: every frame there, each
    with its recorded render key and (sets of version 2) its SHA-256, and no frame besides.

    Raises:
        ReferenceSetError: naming the first frame that disagrees, with the bless command.
    """
    from pipeline.render.exr import frame_files

    again = bless_command(scene, Path(folder), settings_of(provenance))
    keys, digests = provenance.get("render_keys", {}), provenance.get("frames_sha256", {})
    first, last = (int(n) for n in provenance["settings"]["frames"])
    try:
        files = frame_files(Path(folder))
    except CrackleError as error:
        raise ReferenceSetError([f"{p}; bless the set again with: {again}" for p in error.problems]) from None
    for number, path in files.items():
        if not (isinstance(number, int) and first <= number <= last):
            raise ReferenceSetError(
                f"{path}: frame {number} is not one of the set's frames {first}-{last} "
                f"({PROVENANCE}); remove it, or bless the set again with: {again}"
            )
    for number in range(frames[0], frames[1] + 1):
        path = files.get(number)
        if path is None:
            raise ReferenceSetError(f"{folder}: frame {number} of the set is missing; bless the set again with: {again}")
        digest = digests.get(str(number))
        if digest is not None and _file_digest(path) != digest:
            raise ReferenceSetError(
                f"{path}: frame {number} is not the frame {PROVENANCE} records (its SHA-256 differs: "
                f"damaged, or copied from another set); bless the set again with: {again}"
            )
        try:
            with OpenEXR.File(str(path), header_only=True) as image:
                recorded = image.header().get("renderKey")
        except Exception:
            recorded = None
        if keys.get(str(number)) is not None and recorded != keys[str(number)]:
            raise ReferenceSetError(
                f"{path}: frame {number} was rendered with other settings than {PROVENANCE} records "
                f"(its render key differs): the set mixes blessings; bless it again with: {again}"
            )


def read_provenance(scene: Scene, folder: Path) -> dict[str, Any]:
    """The provenance of the set in ``folder``.

    Raises:
        ReferenceSetError: no set there (the message gives the bless command), or an unreadable one.
    """
    path = Path(folder) / PROVENANCE
    if not path.is_file():
        raise ReferenceSetError(
            f"{folder}: no reference set for {scene.name} (no {PROVENANCE}); make one with: {bless_command(scene, Path(folder))}"
        )
    try:
        provenance = json.loads(path.read_text())
        settings = provenance["settings"]
        frames = tuple(int(n) for n in settings["frames"])
        if provenance.get("format") != FORMAT or len(frames) != 2:
            raise ValueError("not a crackle reference")
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ReferenceSetError(
            f"{path}: unreadable reference provenance ({error}); bless it again with: {bless_command(scene, Path(folder))}"
        ) from None
    return provenance


def settings_of(provenance: dict[str, Any]) -> ReferenceSettings:
    """The settings a set was blessed with (a set of version 1 records no variant or seed)."""
    settings = provenance["settings"]
    return ReferenceSettings(
        tuple(settings["frames"]),
        tuple(settings["resolution"]) if settings["resolution"] else None,
        settings["spp"],
        settings["denoise"],
        settings.get("variant") or provenance.get("recorded", {}).get("variant"),
        settings.get("seed"),
    )


def check_set(
    scene: Scene,
    folder: Path,
    variant: str,
    atlas: Atlas,
    cache: StageCache | None = None,
    thresholds: Thresholds = Thresholds(),
    pictures_to: Path | None = None,
    render_to: Path | None = None,
    report_to: Path | None = None,
    frames: tuple[int, int] | None = None,
) -> tuple[DiffReport, dict[str, Any]]:
    """Render the set's frames at its settings and compare them with it.

    Args:
        render_to: where the new frames go (None: a temporary folder, removed afterwards).
        report_to: write the HTML report here (``index.html``).
        frames: check only these of the set's frames (None: all of them).

    The new frames are rendered as the reference's were, two independent halves with their
    noise (``variance=True``), so that the comparison is the noise test of
    :func:`pipeline.check.diff.compare_frames`; ``scene`` with another ``seed`` (``--seed``)
    re-renders the same picture with other noise, which must pass.

    Raises:
        ReferenceSetError: no set in ``folder``.
    """
    provenance = read_provenance(scene, folder)
    settings = settings_of(provenance)
    if frames is not None:
        first, last = settings.frames
        if not (first <= frames[0] <= frames[1] <= last):
            raise ReferenceSetError(f"--frames {frames[0]}-{frames[1]}: the set in {folder} holds frames {first}-{last} only")
        settings = dataclasses.replace(settings, frames=tuple(frames))
    verify_set(scene, folder, provenance, settings.frames)
    with tempfile.TemporaryDirectory(prefix="crackle-check-") as scratch:
        out = Path(render_to) if render_to else Path(scratch)
        render_sequence(scene, settings.request(out, variant), atlas, cache)
        context = {
            "scene": str(scene.path),
            "reference": f"{folder} (blessed {provenance.get('date')} with "
            f"{provenance['recorded'].get('variant')}, {provenance['recorded'].get('spp')} spp)",
            "this render": f"{variant}, seed {scene.seed}",
            "if the change is intended, bless it again": bless_command(scene, Path(folder), settings_of(provenance)),
        }
        report = diff(
            Path(folder),
            out,
            thresholds,
            pictures_to,
            only=range(settings.frames[0], settings.frames[1] + 1),
            report_to=report_to,
            report_context=context,
            report_title=f"crackle reference check: {scene.name} against {folder}",
        )
    return report, provenance


def assert_matches_reference(
    scene_path: Path | str,
    folder: Path | str | None = None,
    report_to: Path | str | None = None,
    thresholds: Thresholds = Thresholds(),
    atlas: Atlas | None = None,
) -> DiffReport:
    """For users' own tests: render a scene's reference frames and fail unless they match.

    ``assert_matches_reference("scenes/icefield.toml")`` renders the frames of
    ``scenes/references/icefield/`` at their settings; on a difference it raises AssertionError
    with the table, where the pictures are (``report_to``, default a temporary folder that is
    kept only when the check fails) and the bless command. A missing set raises :class:`ReferenceSetError` with the
    bless command.
    """
    from pipeline.check.diff import report_table
    from pipeline.render.variants import choose_variant
    from pipeline.scene.loader import load_scene

    atlas = atlas or Atlas.default()
    scene = load_scene(Path(scene_path), atlas)
    folder = Path(folder) if folder else default_reference_folder(scene)
    read_provenance(scene, folder)  # a missing set fails before any render
    pictures = Path(report_to) if report_to else Path(tempfile.mkdtemp(prefix=f"crackle-{scene.name}-check-"))
    report, _ = check_set(
        scene, folder, choose_variant(scene.render.variant), atlas, StageCache(None), thresholds, pictures, report_to=pictures
    )
    if report.passed and report_to is None:
        shutil.rmtree(pictures, ignore_errors=True)
    if not report.passed:
        raise AssertionError(
            f"{scene.name} differs from its reference in {folder}/:\n{report_table(report)}\n"
            f"report: {pictures / 'index.html'} (pictures: reference | test | error in {pictures}/)\n"
            f"if the change is intended: {bless_command(scene, folder, settings_of(read_provenance(scene, folder)))}"
        )
    return report
