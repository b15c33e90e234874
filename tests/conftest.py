"""Shared fixtures: the shipped atlas and small hand-made patterns."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

from pipeline.crack.atlas import Atlas
from pipeline.crack.pattern import Arc, CrackPattern
from pipeline.crack.profile import ProfileCurve
from pipeline.crack.template import CrackTemplate, NodeProfiles

REPO = Path(__file__).resolve().parent.parent
ATLAS_ROOT = REPO / "atlas"

# Property tests draw the same cases on every run by default, so that a submission passes or fails
# CI on its own code, not on the luck of the draw (a random draw once failed CI on a growth bug no
# change had touched). HYPOTHESIS_PROFILE=explore draws fresh cases on every run, to hunt for new
# counterexamples; add what it finds to its test as an @example.
settings.register_profile("repeatable", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))


@pytest.fixture(scope="session", autouse=True)
def private_stage_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The commands' stage cache for this test session (and the CLI processes it starts), never
    the user's ~/.cache/crackle."""
    root = tmp_path_factory.mktemp("crackle-cache")
    os.environ["CRACKLE_CACHE"] = str(root)
    # The variant probe's verdicts too (one probe per session, not one per CLI process), beside
    # the stage cache as by default (in it, the cache would take the folder for a user's).
    os.environ["CRACKLE_VARIANT_CACHE"] = str(tmp_path_factory.mktemp("crackle-variants") / "variants.json")
    return root


@pytest.fixture(scope="session")
def atlas() -> Atlas:
    return Atlas(ATLAS_ROOT)


@pytest.fixture(scope="session")
def shipped_templates(atlas: Atlas) -> dict[str, CrackTemplate]:
    return {key: atlas.load(key) for key in atlas.keys()}


V_PROFILE = ProfileCurve(np.array([[-0.01, 0.0], [0.0, 0.02], [0.01, 0.0]]))


def template_of(pattern: CrackPattern, name: str = "test", material: str = "stone") -> CrackTemplate:
    """``pattern`` with the V profile on every way."""
    profiles = tuple(NodeProfiles.uniform(pattern.ways(n), V_PROFILE) for n in range(pattern.node_count))
    return CrackTemplate(name, material, pattern, profiles, description="a test template")


@pytest.fixture
def y_pattern() -> CrackPattern:
    """A Y: root -> 1 (length 1 along +x), then 1 -> 2 (+45 deg) and 1 -> 3 (-45 deg)."""
    return CrackPattern(4, (Arc(0, 1, 1.0, 0.0), Arc(1, 2, 0.5, np.pi / 4), Arc(1, 3, 0.5, -np.pi / 4)))


@pytest.fixture
def square_pattern() -> CrackPattern:
    """A unit square walked counter-clockwise from the root, closed by a closing arc 3 -> 0."""
    quarter = np.pi / 2
    arcs = (Arc(0, 1, 1.0, 0.0), Arc(1, 2, 1.0, quarter), Arc(2, 3, 1.0, quarter), Arc(3, 0, 1.0, quarter, closing=True))
    return CrackPattern(4, arcs)


@pytest.fixture(scope="session")
def variant() -> str:
    """The Mitsuba variant the render tests use: the best this machine runs (probed once per session)."""
    from pipeline.render.variants import choose_variant

    return choose_variant("auto")
