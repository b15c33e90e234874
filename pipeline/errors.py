"""The one exception hierarchy of crackle.

Every error a user can cause is a :class:`CrackleError`; the command line turns it into a
message on stderr and exit code 2. Each area of the pipeline has its own subclass so that
callers can catch exactly what they expect.
"""

from __future__ import annotations

from collections.abc import Sequence


class CrackleError(Exception):
    """Base class of every error crackle reports to a user.

    ``problems`` holds one line per problem found (validation collects them all before it
    raises); ``str(error)`` joins them.
    """

    def __init__(self, problems: str | Sequence[str]) -> None:
        if isinstance(problems, str):
            problems = (problems,)
        self.problems: tuple[str, ...] = tuple(problems)
        super().__init__("\n".join(self.problems))


class ProfileError(CrackleError):
    """A profile curve (cross section) is malformed or two profiles cannot be interpolated."""


class PatternError(CrackleError):
    """A crack pattern graph is malformed (bad arc, unreachable node, ...)."""


class TemplateError(CrackleError):
    """A template's profiles do not fit its pattern (wrong ways through a node, ...)."""


class SynthesisError(CrackleError):
    """A pattern generator or perturb/smooth step got parameters it cannot work with."""


class AtlasError(CrackleError):
    """An atlas file is invalid, or a template or material name is unknown."""


class MeshError(CrackleError):
    """A mesh cannot be used (non-finite, degenerate, non-manifold) or an anchor is off it."""


class VolumeError(CrackleError):
    """A carving volume cannot be built (a tube, a junction or their union is not a valid solid)."""


class CrackSetupError(CrackleError):
    """A crack cannot be set up on its object; ``field`` names the input that caused it (a scene
    key such as ``toward``, or the command-line option of the same name), so that every caller
    reports the problem under that field."""

    def __init__(self, field: str, problems: str | Sequence[str]) -> None:
        super().__init__(problems)
        self.field = field
