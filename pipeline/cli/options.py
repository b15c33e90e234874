"""Argument types and the option groups commands share (one definition each, one help text)."""

from __future__ import annotations

import argparse
import contextlib
import math
from collections.abc import Sequence

import numpy as np

from pipeline.errors import CrackleError
from pipeline.scene.model import VARIANTS


def vector(text: str, size: int = 3) -> np.ndarray:
    """``"X,Y,Z"`` as a float array (argparse type)."""
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        values = []
    from pipeline.validation import MAX_MAGNITUDE

    if len(values) != size or not all(np.isfinite(values)) or max(map(abs, values), default=0) > MAX_MAGNITUDE:
        raise argparse.ArgumentTypeError(
            f"expected {size} comma-separated numbers of magnitude at most {MAX_MAGNITUDE:g}, got {text[:80]!r}"
        )
    return np.array(values)


def frame_range(text: str) -> tuple[int, int]:
    """``"A-B"`` (inclusive, A <= B, both >= 0) or a single frame ``"A"`` (argparse type)."""
    parts = text.split("-")
    try:
        first, last = (int(parts[0]), int(parts[-1])) if len(parts) in (1, 2) else (None, None)
    except ValueError:
        first, last = None, None
    if first is None or last is None or first < 0 or last < first:
        raise argparse.ArgumentTypeError(f"expected a frame range A-B with 0 <= A <= B, got {text!r}")
    from pipeline.validation import frame_range_problem

    problem = frame_range_problem(first, last)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return first, last


def frame_number(text: str) -> int:
    """A frame number ``N >= 0`` (argparse type)."""
    first, last = frame_range(text)
    if first != last:
        raise argparse.ArgumentTypeError(f"expected one frame number, got {text!r}")
    return first


def finite(text: str) -> float:
    from pipeline.validation import MAX_MAGNITUDE

    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text[:80]!r}")
    if abs(value) > MAX_MAGNITUDE:
        raise argparse.ArgumentTypeError(f"expected a number of magnitude at most {MAX_MAGNITUDE:g}, got {text[:80]!r}")
    return value


def positive(text: str) -> float:
    from pipeline.validation import MAX_MAGNITUDE, MIN_POSITIVE

    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text[:80]!r}")
    if not MIN_POSITIVE <= value <= MAX_MAGNITUDE:
        raise argparse.ArgumentTypeError(f"expected a number from {MIN_POSITIVE:g} to {MAX_MAGNITUDE:g}, got {text[:80]!r}")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not 0 < value <= 2**31 - 1:
        raise argparse.ArgumentTypeError(f"expected a whole number > 0 (at most {2**31 - 1}), got {text[:80]!r}")
    return value


def wxh(text: str) -> tuple[int, int]:
    try:
        width, height = (int(part) for part in text.lower().split("x"))
    except ValueError:
        width = height = 0
    if not (0 < width <= 16384 and 0 < height <= 16384):
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, e.g. 640x360, got {text!r}")
    return width, height


def atlas_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--atlas", metavar="DIR", help="atlas folder (default: $CRACKLE_ATLAS or the repository's atlas/)")


def quiet_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress lines (errors and warnings still)")


def variant_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--variant", choices=VARIANTS, help="Mitsuba variant (default: the scene's render.variant)")


def render_options(parser: argparse.ArgumentParser, frames_help: str) -> None:
    """What ``render``, ``wedge`` and ``reference bless`` override of a scene's render settings."""
    parser.add_argument("--frames", type=frame_range, metavar="A-B", help=frames_help)
    parser.add_argument("--spp", type=positive_int, metavar="N", help="samples per pixel (default: the scene's)")
    parser.add_argument("--resolution", type=wxh, metavar="WxH", help="e.g. 640x360 (default: the scene's)")


def anchor_options(parser: argparse.ArgumentParser, required: bool) -> None:
    """The template, anchor and direction of a crack (``carve`` takes them from a scene instead)."""
    parser.add_argument("--template", required=required, metavar="MATERIAL/NAME", help="the atlas template")
    anchor = parser.add_mutually_exclusive_group(required=required)
    anchor.add_argument("--at", type=vector, metavar="X,Y,Z", help="anchor point on the surface")
    anchor.add_argument(
        "--ray",
        type=lambda t: vector(t, 6),
        metavar="OX,OY,OZ,DX,DY,DZ",
        help="anchor where this ray first hits the surface (e.g. a staff striking ice)",
    )
    parser.add_argument(
        "--toward",
        type=vector,
        required=required,
        metavar="DX,DY,DZ",
        help="direction of the pattern's reference axis (projected onto the surface)",
    )


def crack_options(parser: argparse.ArgumentParser) -> None:
    """The fields of a scene's ``[[objects.cracks]]`` table that ``carve`` and ``grow`` take as
    options (same names, same meaning), so a crack carved here is the one a scene renders."""
    parser.add_argument(
        "--scale",
        type=positive,
        help="object units per pattern unit (default: 0.25 of the "
        "mesh's bounding-box diagonal, so a template spans about half the object)",
    )
    parser.add_argument("--depth", type=positive, metavar="D", help="make the deepest cross section this deep (object units)")
    parser.add_argument("--width", type=positive, metavar="W", help="make the widest cross section this wide (object units)")
    parser.add_argument("--seed", type=int, help="re-synthesize the template from its recipe with this seed")
    parser.add_argument("--carrier", action="store_true", help="map onto a smooth carrier surface (bumpy meshes)")
    parser.add_argument(
        "--repair", action="store_true", help="close an open mesh first: join rim points on one spot, cap holes with flat fans"
    )
    parser.add_argument("--no-resample", action="store_true", help="skip the adaptive resampling of the skeleton")
    parser.add_argument(
        "--no-impact",
        action="store_true",
        help="no crushed zone at the root (a glass or ice template's crater; a scene's impact = false)",
    )
    timing = parser.add_mutually_exclusive_group()
    timing.add_argument(
        "--duration",
        type=positive,
        metavar="S",
        help="seconds from --start-time until the crack reaches its farthest node (default 1)",
    )
    timing.add_argument(
        "--speed", type=positive, metavar="V", help="propagation speed, object units per second (instead of --duration)"
    )
    parser.add_argument(
        "--growth-time", type=positive, metavar="TAU", help="seconds a cross section takes to grow (default 0.25)"
    )
    parser.add_argument("--start-time", type=finite, metavar="T", help="seconds at which the crack starts (default 0)")


def crack_spec(arguments: argparse.Namespace, grows: bool):  # -> CrackSpec
    """The crack ``carve`` and ``grow`` describe with their options: the same type a scene's
    ``[[objects.cracks]]`` table loads into, prepared by the same code."""
    from pipeline.scene.model import NO_IMPACT, CrackSpec, Impact

    def triple(vector: np.ndarray | None) -> tuple[float, ...] | None:
        return None if vector is None else tuple(float(v) for v in vector)

    start = arguments.start_time if arguments.start_time is not None else (0.0 if grows else None)
    return CrackSpec(
        template=arguments.template,
        template_file=None,
        at=triple(arguments.at),
        ray=triple(arguments.ray),
        toward=triple(arguments.toward),
        scale=arguments.scale,
        seed=arguments.seed,
        speed=arguments.speed,
        growth_time=arguments.growth_time,
        start_time=start,
        carrier=arguments.carrier,
        resample=not arguments.no_resample,
        depth=arguments.depth,
        width=arguments.width,
        duration=arguments.duration,
        impact=NO_IMPACT if arguments.no_impact else Impact(),
    )


@contextlib.contextmanager
def options_named(mesh: str):
    """Report a crack's setup problems under the command-line option that caused them."""
    from pipeline.errors import CrackSetupError

    try:
        yield
    except CrackSetupError as error:
        option = "--" + error.field.replace("_", "-")
        raise CrackleError([f"{mesh}: {option}: {as_options(p)}" for p in error.problems]) from None


def as_options(problem: str) -> str:
    """A scene-worded hint (``ray = [5.0, 5.0, 5.0, -0.86, -1.0, -1.0]``) as the option to type
    (``--ray=5.0,5.0,5.0,-0.86,-1.0,-1.0``)."""
    import re

    return re.sub(r"\b(ray|at|toward) = \[([^\]]*)\]", lambda m: f"--{m.group(1)}={m.group(2).replace(' ', '')}", problem)


def cache_options(parser: argparse.ArgumentParser, can_turn_off: bool = True) -> None:
    parser.add_argument(
        "--cache",
        metavar="DIR",
        help="stage cache folder (default: $CRACKLE_CACHE, else $XDG_CACHE_HOME/crackle, else ~/.cache/crackle)",
    )
    if can_turn_off:
        parser.add_argument("--no-cache", action="store_true", help="compute every stage, store nothing")


VECTOR_OPTIONS = ("--at", "--ray", "--toward")


def join_negative_vectors(argv: Sequence[str]) -> list[str]:
    """``--at -1,2,3`` as ``--at=-1,2,3``: argparse would take ``-1,2,3`` for an option."""
    joined: list[str] = []
    tokens = list(argv)
    k = 0
    while k < len(tokens):
        token = tokens[k]
        following = tokens[k + 1] if k + 1 < len(tokens) else ""
        if token in VECTOR_OPTIONS and following[:1] == "-" and following[1:2].replace(".", "0").isdigit():
            joined.append(f"{token}={following}")
            k += 2
            continue
        joined.append(token)
        k += 1
    return joined


THRESHOLD_HELP = (
    "override a threshold (repeatable): beauty.flip, beauty.rel_mse, albedo.tolerance, N.tolerance, "
    "depth.tolerance, data.share, crack.iou, crack.mad (plain frames); noise.alpha, noise.tolerance, "
    "noise.floor (frames with their noise: references)"
)
