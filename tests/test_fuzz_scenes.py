"""Issue 10: a fuzz test of scene files. Mutations of a valid scene (a value swapped for another
type or an extreme number, a key dropped) must end in a valid scene or a clear CrackleError, never
any other exception, and within a time bound. Issue 31 adds numbers at the edges (denormals, NaN,
1e308 in vectors) and file fields naming devices, pipes, folders and names too long."""

from __future__ import annotations

import copy
import math
import os
import tempfile
import time
import tomllib
from pathlib import Path

import tomli_w
from conftest import ATLAS_ROOT, REPO
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st

from pipeline.crack.atlas import Atlas
from pipeline.errors import CrackleError
from pipeline.scene.loader import load_scene
from pipeline.stages.frames import prepare

BASE = REPO / "tests" / "data" / "scenes" / "tiny_ice.toml"
DOCUMENT = tomllib.loads(BASE.read_text())

REPLACEMENTS = [
    "",
    "x" * 300,
    "ice/impact",
    True,
    False,
    0,
    -1,
    1,
    2**31,
    2**63 - 1,
    -(2**63),
    0.0,
    -0.0,
    1e-300,
    1e308,
    -1e308,
    math.inf,
    -math.inf,
    [],
    [0.0],
    [1.0, 2.0],
    [0.0, 0.0, 0.0],
    [1e308, 1e308, 1e308],
    [[1, 2], [3]],
    {},
    {"x": 1},
    5e-324,
    -5e-324,
    1e-320,
    math.nan,
    [5e-324, 5e-324, 5e-324],
    [1e308, 0.0, 0.0],
    [1e-200, 1e-200, 1e-200],
    [math.nan, 0.0, 1.0],
    "/dev/zero",
]

#: What a file field may name that is no file to read: devices, a pipe, a folder, a name too long.
PIPES = Path(tempfile.mkdtemp(prefix="crackle-fuzz-"))
os.mkfifo(PIPES / "pipe.off")
os.mkfifo(PIPES / "pipe.png")
FILE_VALUES = [
    "/dev/zero",
    "/dev/urandom",
    str(PIPES / "pipe.off"),
    str(PIPES / "pipe.png"),
    str(PIPES),
    "m" * 300 + ".off",
    "/dev/null",
    "missing.toml",
]
#: Where a scene names a file: (path of the table, key, what replaces it there).
FILE_FIELDS = [
    (("objects", 1), "mesh", "primitive"),
    (("objects", 1, "cracks", 0), "template_file", "template"),
    (("objects", 0, "material"), "texture", None),
    (("environment",), "file", None),
]


def paths(value: object, prefix: tuple = ()) -> list[tuple]:
    """Every path to a value inside the document (keys of tables, indices of lists)."""
    found = [prefix] if prefix else []
    if isinstance(value, dict):
        for key, item in value.items():
            found += paths(item, prefix + (key,))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            found += paths(item, prefix + (index,))
    return found


PATHS = paths(DOCUMENT)


def mutated(path: tuple, replacement: object, drop: bool) -> dict:
    document = copy.deepcopy(DOCUMENT)
    parent = document
    for step in path[:-1]:
        parent = parent[step]
    if drop and isinstance(parent, dict):
        del parent[path[-1]]
    elif drop:
        parent.pop(path[-1])
    else:
        parent[path[-1]] = replacement
    return document


def with_file(document: dict, field: tuple, value: str) -> dict:
    """``document`` with a file field set to ``value`` (the field it replaces removed)."""
    where, key, instead = field
    table = document
    for step in where:
        table = table[step]
    if key == "file":
        table["type"] = "envmap"
        table.pop("radiance", None)
    table.pop(instead, None) if instead else None
    if key == "mesh":
        table.pop("size", None)
    table[key] = value
    return document


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    path=st.sampled_from(PATHS),
    replacement=st.sampled_from(REPLACEMENTS),
    drop=st.booleans(),
    second=st.one_of(st.none(), st.tuples(st.sampled_from(PATHS), st.sampled_from(REPLACEMENTS))),
    file=st.one_of(st.none(), st.tuples(st.sampled_from(FILE_FIELDS), st.sampled_from(FILE_VALUES))),
)
def test_mutated_scenes_are_valid_or_a_clear_error(
    tmp_path: Path, path: tuple, replacement: object, drop: bool, second: tuple | None, file: tuple | None
) -> None:
    document = mutated(path, replacement, drop)
    if file is not None:
        try:
            document = with_file(document, *file)
        except (KeyError, IndexError, TypeError, AttributeError):
            pass  # the mutation removed the table
    if second is not None:
        try:
            parent = document
            for step in second[0][:-1]:
                parent = parent[step]
            parent[second[0][-1]] = second[1]
        except (KeyError, IndexError, TypeError):
            pass  # the first mutation removed the place of the second
    scene_path = tmp_path / "fuzz.toml"
    try:
        scene_path.write_text(tomli_w.dumps(document))
    except (TypeError, ValueError):
        reject()  # not expressible in TOML (e.g. a list of tables and numbers): draw another
    started = time.perf_counter()
    try:
        scene = load_scene(scene_path, Atlas(ATLAS_ROOT))
        prepare(scene, Atlas(ATLAS_ROOT))
    except CrackleError as error:
        assert str(scene_path) in str(error)  # every message names the file
    assert time.perf_counter() - started < 60, "validation must stay bounded"
