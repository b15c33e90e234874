"""What the commands print and the context they share: progress, sizes, the atlas and cache they use."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.errors import CrackleError


def atlas_of(arguments: argparse.Namespace):  # -> Atlas; imported lazily to keep --help fast
    from pipeline.crack.atlas import Atlas

    return Atlas(Path(arguments.atlas)) if arguments.atlas else Atlas.default()


class Progress:
    """Progress of long work on stderr: a tqdm bar on a terminal (redrawn in place, with rate and
    time left), one plain line per step otherwise (render farms and CI logs read those, and a
    redrawn bar would write a line per redraw there), nothing when ``quiet``.

    Called as ``progress(done, total, message)`` after each step; the bar closes at ``total``.
    """

    def __init__(self, quiet: bool = False, stream=None) -> None:
        self.quiet = quiet
        self.stream = stream or sys.stderr
        self._bar = None

    def __call__(self, done: int, total: int, message: str) -> None:
        if self.quiet:
            return
        if not self.stream.isatty():
            print(f"{done}/{total} {message}", file=self.stream, flush=True)
            return
        from tqdm import tqdm

        if self._bar is None or self._bar.total != total or done < self._bar.n:
            self.close()
            self._bar = tqdm(total=total, file=self.stream, unit="step", dynamic_ncols=True, leave=True)
        self._bar.set_postfix_str(message, refresh=False)
        self._bar.update(done - self._bar.n)
        if done >= total:
            self.close()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def progress_for(arguments: argparse.Namespace) -> Progress:
    return Progress(getattr(arguments, "quiet", False))


def check_writable_folder(folder: Path, option: str) -> None:
    """Fail before any work when ``folder`` (or the nearest existing folder above it) cannot be
    written: finding out after the geometry and the first render wastes minutes."""
    from pipeline.atomic import writable_problem

    problem = writable_problem(folder)
    if problem:
        raise CrackleError(f"{option} {folder}: {problem}; choose another folder")


def print_schedule(graph, stream, quiet: bool = False) -> None:  # graph: SceneGraph
    """Each crack's start and completion (seconds and frames), and warnings about them (measured
    against the scene's frames) on stderr."""
    from pipeline.stages.graph import schedule_report

    lines, warnings = schedule_report(graph.schedule(), graph.scene.render.frames, graph.scene.render.fps)
    for line in [] if quiet else lines:
        print(f"  {line}", file=stream)
    for warning in warnings:
        print(f"crackle: warning: {graph.scene.path}: {warning}", file=sys.stderr)


def stage_cache(arguments: argparse.Namespace):  # -> StageCache
    from pipeline.stages.cache import StageCache, default_cache_root

    if getattr(arguments, "no_cache", False):
        return StageCache(None)
    root = Path(arguments.cache) if getattr(arguments, "cache", None) else default_cache_root()
    return StageCache(root, warn=lambda message: print(f"crackle: warning: {message}", file=sys.stderr))


def size_text(count: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if count < 1024 or unit == "GiB":
            return f"{count:.0f} {unit}" if unit == "B" else f"{count:.1f} {unit}"
        count /= 1024
    return f"{count} B"
