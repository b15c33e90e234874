"""The codebase keeps the rules its docs claim: the import floors of ``pipeline/__init__.py``, one
error class per area with a unique name that shadows no builtin and is raised somewhere, and a
command line whose every option is in the generated reference."""

from __future__ import annotations

import ast
import builtins
import importlib
import pkgutil
from pathlib import Path

import pytest
from conftest import REPO

import pipeline
from pipeline.errors import CrackleError

PACKAGE = REPO / "pipeline"

#: The floors of ``pipeline/__init__.py``'s docstring: a module imports only from its floor or below.
FLOORS = {
    "pipeline": 0, "pipeline.errors": 0, "pipeline.atomic": 0, "pipeline.materials": 0, "pipeline.layers": 0,
    "pipeline.validation": 0,
    "pipeline.crack": 1,
    "pipeline.geometry": 2,
    "pipeline.scene": 3,
    "pipeline.render": 4, "pipeline.preview": 4, "pipeline.export": 4,
    "pipeline.stages": 5,
    "pipeline.check": 6, "pipeline.edit": 6,
    "pipeline.cli": 7,
}  # fmt: skip


def floor_of(module: str) -> int:
    parts = module.split(".")
    for count in range(len(parts), 0, -1):
        name = ".".join(parts[:count])
        if name in FLOORS:
            return FLOORS[name]
    raise AssertionError(f"{module} has no floor: add it to FLOORS and to pipeline/__init__.py")


def module_name(path: Path) -> str:
    name = ".".join(path.relative_to(REPO).with_suffix("").parts)
    return name.removesuffix(".__init__")


SOURCES = sorted(PACKAGE.rglob("*.py"))


@pytest.mark.parametrize("path", SOURCES, ids=[module_name(p) for p in SOURCES])
def test_every_import_is_from_the_modules_floor_or_below(path: Path) -> None:
    """Imports inside functions too: a lazy import is a dependency all the same."""
    here = floor_of(module_name(path))
    above = []
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("pipeline"):
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names if alias.name.startswith("pipeline")]
        above += [f"{name} (line {node.lineno})" for name in names if floor_of(name) > here]
    assert above == []


def importers_of(libraries: tuple[str, ...]) -> list[str]:
    importers = []
    for path in SOURCES:
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []  # fmt: skip
            if any(name.split(".")[0] in libraries for name in names):
                importers.append(module_name(path))
    return sorted(set(importers))


def test_mitsuba_is_imported_by_the_render_backend_only() -> None:
    assert importers_of(("mitsuba", "drjit")) == ["pipeline.render.mitsuba_backend"]


@pytest.mark.parametrize(("library", "module"), [("pxr", "pipeline.export.usd"), ("mujoco", "pipeline.geometry.rigid_bodies")])
def test_usd_and_mujoco_each_have_one_module(library: str, module: str) -> None:
    assert importers_of((library,)) == [module]


def all_errors() -> list[type[CrackleError]]:
    for info in pkgutil.walk_packages(pipeline.__path__, "pipeline."):
        # Not Mitsuba's module (its errors are RenderError), nor a __main__ (it runs the command).
        if info.name != "pipeline.render.mitsuba_backend" and not info.name.endswith("__main__"):
            importlib.import_module(info.name)
    found, todo = [], [CrackleError]
    while todo:
        error = todo.pop()
        found.append(error)
        todo += error.__subclasses__()
    return sorted(set(found), key=lambda error: error.__name__)


ERRORS = all_errors()


def raised_names() -> set[str]:
    names = set()
    for path in SOURCES:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call):
                function = node.exc.func
                names.add(function.id if isinstance(function, ast.Name) else getattr(function, "attr", ""))
    return names


RAISED = raised_names()


def test_error_names_are_unique_and_shadow_no_builtin() -> None:
    names = [error.__name__ for error in ERRORS]
    assert len(names) == len(set(names)), names
    assert [name for name in names if hasattr(builtins, name)] == []


@pytest.mark.parametrize("error", ERRORS, ids=[e.__name__ for e in ERRORS])
def test_every_error_class_says_what_it_is_for_and_is_raised(error: type[CrackleError]) -> None:
    assert error.__doc__ and len(error.__doc__.split()) >= 5, f"{error.__name__} needs a docstring saying when"
    # Every class is raised somewhere (or is the base of classes that are): no dead error types.
    raised = RAISED
    family = {e.__name__ for e in ERRORS if issubclass(e, error)}
    assert family & raised, f"{error.__name__} is never raised; remove it or raise it"


def test_an_error_joins_its_problems() -> None:
    error = CrackleError(["a.toml:3: x: first", "a.toml:4: y: second"])
    assert str(error) == "a.toml:3: x: first\na.toml:4: y: second" and error.problems[1].endswith("second")


def test_the_cli_reference_is_current() -> None:
    from pipeline.cli.docs import cli_reference

    written = (REPO / "docs" / "reference" / "cli.md").read_text()
    assert written == cli_reference(), "regenerate it: .venv/bin/python -m pipeline.cli.docs > docs/reference/cli.md"


def test_the_exr_layer_reference_is_current() -> None:
    from pipeline.layers import reference

    written = (REPO / "docs" / "reference" / "exr-layers.md").read_text()
    assert written == reference(), "regenerate it: .venv/bin/python -m pipeline.layers > docs/reference/exr-layers.md"


def test_every_option_of_every_command_says_what_it_does() -> None:
    import argparse

    from pipeline.cli import build_parser
    from pipeline.cli.docs import _subcommands

    silent = []
    todo = [("crackle", build_parser())]
    while todo:
        name, parser = todo.pop()
        todo += [(f"{name} {sub}", p) for sub, p, _ in _subcommands(parser)]
        for action in parser._actions:
            if not isinstance(action, (argparse._HelpAction, argparse._SubParsersAction, argparse._VersionAction)):
                if not (action.help or "").strip():
                    silent.append(f"{name} {'/'.join(action.option_strings) or action.dest}")
    assert silent == []


def quick_start() -> list[str]:
    """The commands of the README's quick start, in order."""
    text = (REPO / "README.md").read_text()
    block = text.split("<!-- quick start:", 1)[1].split("<!-- end of quick start -->", 1)[0]
    return [line.strip() for line in block.splitlines() if line.strip().startswith(".venv/bin/crackle ")]


def test_the_readme_is_short_and_starts_with_the_user() -> None:
    text = (REPO / "README.md").read_text()
    assert len(text.splitlines()) <= 150
    assert text.index("## Set up and run") < text.index("## Five minutes") < text.index("## Documentation")


def test_every_link_in_the_docs_leads_to_a_file() -> None:
    import re

    broken = []
    for page in [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if not target.startswith(("http://", "https://")) and not (page.parent / target).exists():
                broken.append(f"{page.relative_to(REPO)} -> {target}")
    assert broken == []


@pytest.mark.slow
@pytest.mark.render
def test_every_command_of_the_quick_start_runs(tmp_path: Path) -> None:
    """In a copy of the paths it writes (renders/quick/ under a temporary folder), in order."""
    import os
    import shlex
    import subprocess
    import sys

    commands = quick_start()
    assert len(commands) >= 5
    for command in commands:
        words = [word.replace("renders/quick", str(tmp_path / "quick")) for word in shlex.split(command)]
        words = [str(REPO / w) if (REPO / w).exists() and not w.startswith("-") else w for w in words[1:]]
        result = subprocess.run(
            [sys.executable, "-m", "pipeline.cli", *words],
            capture_output=True,
            text=True,
            cwd=tmp_path,
            env={**os.environ, "CRACKLE_ATLAS": str(REPO / "atlas")},
            timeout=600,
        )
        assert result.returncode == 0, f"{command}\n{result.stdout}\n{result.stderr}"


def test_a_render_request_pickles_and_how_it_runs_is_not_in_the_render_key(tmp_path: Path) -> None:
    """One request for every entry point: Dask pickles it to workers, and a chunk (frames, threads,
    keep_going) renders frames with the keys the whole sequence gives them."""
    import dataclasses
    import pickle

    from pipeline.crack.atlas import Atlas
    from pipeline.scene.loader import load_scene
    from pipeline.stages.cache import StageCache
    from pipeline.stages.graph import SceneGraph
    from pipeline.stages.request import RenderRequest
    from pipeline.stages.sequence import render_key_settings

    request = RenderRequest((0, 3), tmp_path, "llvm_ad_rgb", (20, 10), 8, denoise=True)
    assert pickle.loads(pickle.dumps(request)) == request
    chunk = dataclasses.replace(request.chunk(2, 3), keep_going=True, threads=1, force=True)
    assert chunk.frames == (2, 3) and chunk.resolution == request.resolution

    def key(r: RenderRequest) -> str:
        settings = render_key_settings(r.variant, r.resolution, r.spp, bool(r.denoise), r.backend, r.variance)
        scene = load_scene(REPO / "tests" / "data" / "scenes" / "tiny_ice.toml", Atlas(REPO / "atlas"))
        return SceneGraph(scene, Atlas(REPO / "atlas"), StageCache(None)).render_key(3, settings)

    assert key(chunk) == key(request)
    assert key(dataclasses.replace(request, spp=9)) != key(request)


def test_cache_entries_pickled_before_the_sweep_was_split_still_load() -> None:
    """A mapping entry pickled before issue 33 names ``pipeline.geometry.volume.Chain``."""
    import pickle

    from pipeline.geometry.sweep.chain import Chain, ChainSchedule

    for cls in (Chain, ChainSchedule):
        # Protocol 0 names a class as text, so the module can be swapped as an old entry had it.
        old = pickle.dumps(cls, protocol=0).replace(b"pipeline.geometry.sweep.chain", b"pipeline.geometry.volume")
        assert b"pipeline.geometry.volume" in old and pickle.loads(old) is cls


def test_no_module_imports_another_modules_private_name() -> None:
    """What modules share is public (promoted when the sweep and the cutter were split)."""
    private = []
    for path in SOURCES:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("pipeline"):
                private += [
                    f"{module_name(path)}: {node.module}.{a.name}"
                    for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")
                ]
    assert private == []
