"""Issue 10: a fuzz test of scene files. Mutations of a valid scene (a value swapped for another
type or an extreme number, a key dropped) must end in a valid scene or a clear CrackleError, never
any other exception, and within a time bound."""

from __future__ import annotations

import copy
import math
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
    "", "x" * 300, "ice/impact", True, False, 0, -1, 1, 2**31, 2**63 - 1, -(2**63), 0.0, -0.0, 1e-300, 1e308, -1e308,
    math.inf, -math.inf, [], [0.0], [1.0, 2.0], [0.0, 0.0, 0.0], [1e308, 1e308, 1e308], [[1, 2], [3]], {}, {"x": 1},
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


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(path=st.sampled_from(PATHS), replacement=st.sampled_from(REPLACEMENTS), drop=st.booleans(),
       second=st.one_of(st.none(), st.tuples(st.sampled_from(PATHS), st.sampled_from(REPLACEMENTS))))
def test_mutated_scenes_are_valid_or_a_clear_error(tmp_path: Path, path: tuple, replacement: object, drop: bool,
                                                   second: tuple | None) -> None:
    document = mutated(path, replacement, drop)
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
