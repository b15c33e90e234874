"""Frames on a Dask cluster: ``crackle render --workers N`` or ``--scheduler ADDRESS``.

The unit of work is a chunk of consecutive frames (what a farm manager dispatches with
``--frames A-B``): a worker renders it with :func:`pipeline.stages.sequence.render_sequence`,
keeping its renderer loaded across the chunk and taking prepared geometry from the shared stage
cache. Before any chunk is sent, this process prepares every crack through that cache, so the
workers read the mappings instead of each computing them.

A chunk's failed frames are sent again (twice, preferably to another worker: a preference, not a pin); a frame
done is never redone (its EXR carries its render key), so a retry renders only what failed.
Frames that still fail are returned in ``failed``. Output is the serial render's, byte for byte.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.crack.atlas import Atlas
from pipeline.errors import CrackleError
from pipeline.scene.loader import load_scene
from pipeline.stages.cache import CacheStats, StageCache
from pipeline.stages.graph import SceneGraph
from pipeline.stages.request import RenderRequest
from pipeline.stages.sequence import (
    SequenceSummary,
    SequenceWriteError,
    output_path,
    recorded_render_key,
    render_key_settings,
    render_sequence,
)

#: Attempts per chunk: the first and two retries.
ATTEMPTS = 3
#: Seconds the cluster may have no worker at all, with chunks waiting, before the render gives up
#: (a farm whose last worker died would otherwise wait forever).
NO_WORKER_TIMEOUT = 120.0
#: How often the wait for chunks looks at the cluster (seconds).
POLL_SECONDS = 1.0
PROGRESS_TOPIC = "crackle-progress"


class FarmError(CrackleError):
    """The Dask cluster cannot be reached or started."""


def chunks_of(first: int, last: int, count: int) -> list[tuple[int, int]]:
    """``first..last`` in ``count`` runs of consecutive frames, as even as possible."""
    frames = last - first + 1
    count = max(1, min(count, frames))
    size = math.ceil(frames / count)
    return [(a, min(a + size - 1, last)) for a in range(first, last + 1, size)]


def render_chunk(
    scene_path: str, first: int, last: int, request: RenderRequest, cache_root: str | None, atlas_root: str
) -> dict[str, Any]:
    """Render frames ``first..last`` on this worker (a Dask task; plain arguments, plain result)."""
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        worker = None

    def progress(done: int, total: int, message: str) -> None:
        if worker is not None:
            worker.log_event(PROGRESS_TOPIC, {"message": message})

    atlas = Atlas(Path(atlas_root))
    scene = load_scene(Path(scene_path), atlas)
    cache = StageCache(Path(cache_root) if cache_root else None)
    output_error = None
    try:
        summary = render_sequence(scene, dataclasses.replace(request.chunk(first, last), keep_going=True), atlas, cache, progress)
    except SequenceWriteError as error:  # a full disk: what was written, and why it stopped
        summary, output_error = error.summary, str(error)
    return {
        "worker": worker.address if worker is not None else "local",
        "rendered": list(summary.rendered),
        "skipped": list(summary.skipped),
        "failed": [list(f) for f in summary.failed],
        "cache": summary.cache,
        "seconds": summary.as_json()["seconds"],
        "kernels": summary.as_json()["kernels"],
        "output_error": output_error,
    }


@dataclass(frozen=True)
class Farm:
    """Where a sequence renders: a local cluster of ``workers`` processes, or the running one at
    ``scheduler``.

    Attributes:
        workers: size of a local cluster (one thread each: each process renders with one core).
        scheduler: address of a running scheduler (workers started with ``dask worker``).
        chunks: number of chunks (default: two per worker).
        connect_timeout: how long to wait for the scheduler at ``scheduler``.
        no_worker_timeout: seconds without any worker, chunks waiting, before giving up.
    """

    workers: int | None = None
    scheduler: str | None = None
    chunks: int | None = None
    connect_timeout: str = "20s"
    no_worker_timeout: float = NO_WORKER_TIMEOUT


def render_on_cluster(
    scene_path: Path,
    request: RenderRequest,
    cache_root: Path | None,
    atlas_root: Path,
    farm: Farm,
    progress: Callable[[int, int, str], None] | None = None,
) -> SequenceSummary:
    """Render a sequence on a farm (see :class:`Farm`).

    Args:
        scene_path: the scene file (every worker loads it).
        request: as for :func:`render_sequence` (``threads`` defaults to 1 on a local cluster).
        cache_root: the stage cache every worker reads and fills (None: none; each worker then
            prepares the geometry itself).
        atlas_root: the atlas folder (workers must see the same files).
        farm: the cluster.
        progress: called with (frames done, frames, message) as frames finish, on any worker.

    Raises:
        FarmError: the cluster cannot be started or reached, or has had no worker for
            ``farm.no_worker_timeout`` seconds (the message says what was rendered).
        SequenceWriteError: a frame could not be written (a full disk); every chunk was stopped,
            and its ``summary`` says what was written.
        SceneError: the scene's geometry cannot be prepared (found here, before any chunk is sent).
    """
    frames, out_dir, variant, threads = request.frames, request.out_dir, request.variant, request.threads
    workers, scheduler, chunks = farm.workers, farm.scheduler, farm.chunks
    connect_timeout, no_worker_timeout = farm.connect_timeout, farm.no_worker_timeout
    started = time.perf_counter()
    atlas = Atlas(atlas_root)
    scene = load_scene(scene_path, atlas)
    # The mappings once, here, into the shared cache: workers read them instead of racing to compute.
    preparation = StageCache(cache_root)
    SceneGraph(scene, atlas, preparation).validate()
    prepare_seconds = time.perf_counter() - started
    client, cluster = _client(workers, scheduler, connect_timeout)
    try:
        if cluster is not None:
            # A local cluster's workers register one by one: on a loaded machine the second may
            # not have yet, and chunks (and retries "to another worker") would see only one.
            try:
                from dask.utils import parse_timedelta

                client.wait_for_workers(workers, timeout=parse_timedelta(connect_timeout))
            except TimeoutError:
                pass  # render on the workers that came; the summary says how it went
        addresses = sorted(client.scheduler_info()["workers"])
        if not addresses:
            raise FarmError(f"the Dask cluster at {scheduler} has no workers: start some with `dask worker {scheduler}`")
        threads = threads if threads is not None else (1 if workers else None)
        first, last = frames
        total = last - first + 1
        done = [0]

        def on_progress(event: Any) -> None:
            done[0] = min(total, done[0] + 1)
            if progress:
                message = event[1]["message"] if isinstance(event, tuple) else str(event)
                progress(done[0], total, message)

        client.subscribe_topic(PROGRESS_TOPIC, on_progress)
        chunk_request = dataclasses.replace(request, out_dir=Path(out_dir).absolute(), threads=threads)
        arguments = (chunk_request, str(Path(cache_root).absolute()) if cache_root else None, str(Path(atlas_root).absolute()))
        pending = {}
        for chunk in chunks_of(first, last, chunks or 2 * len(addresses)):
            future = client.submit(render_chunk, str(Path(scene_path).absolute()), *chunk, *arguments, pure=False)
            pending[future] = (chunk, 1, None)
        try:
            results, output_error = _collect(client, pending, addresses, scene_path, arguments, no_worker_timeout)
        except FarmStalled as stalled:
            summary = _summary(
                scene,
                frames,
                out_dir,
                variant,
                stalled.results,
                preparation.stats,
                prepare_seconds,
                time.perf_counter() - started,
            )
            raise FarmError(
                f"{stalled}; {len(summary.rendered)} frame(s) were rendered to {out_dir}/ before "
                f"({', '.join(map(str, summary.rendered)) or 'none'}); start workers and render again "
                "(frames on disk are kept)"
            ) from None
        client.unsubscribe_topic(PROGRESS_TOPIC)
        if progress and done[0] < total:  # events still in flight when the last chunk returned
            progress(total, total, "all chunks done")
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    summary = _summary(
        scene, frames, out_dir, variant, results, preparation.stats, prepare_seconds, time.perf_counter() - started
    )
    if output_error:
        # A chunk cancelled for the full disk may have written frames before it stopped, and
        # reports nothing: what is on disk, whole and of this render, is what was written.
        written = frames_on_disk(SceneGraph(scene, atlas, preparation), request) - set(summary.skipped)
        rendered = tuple(sorted(set(summary.rendered) | written))
        on_disk = tuple(output_path(scene, out_dir, n) for n in sorted(set(rendered) | set(summary.skipped)))
        summary = dataclasses.replace(summary, rendered=rendered, paths=on_disk)
        raise SequenceWriteError(f"{output_error} (on the farm: every chunk was stopped)", summary)
    return summary


def frames_on_disk(graph: SceneGraph, request: RenderRequest) -> set[int]:
    """The frames of ``request`` whose EXR in its folder is whole and holds this render's key."""
    scene = graph.scene
    denoised = scene.render.denoise if request.denoise is None else request.denoise
    settings = render_key_settings(request.variant, request.resolution, request.spp, denoised, request.backend, request.variance)
    first, last = request.frames
    return {
        number
        for number in range(first, last + 1)
        if recorded_render_key(output_path(scene, request.out_dir, number)) == graph.render_key(number, settings)
    }


class FarmStalled(FarmError):
    """No worker has been left for too long; ``results`` are the chunks that came back before."""

    def __init__(self, problems: str, results: list[dict]) -> None:
        super().__init__(problems)
        self.results = results


def scheduler_address_problem(address: str) -> str | None:
    """Why ``address`` is not a scheduler address (None when it looks like one): Dask's own parser
    (``scheme://host:port``), and a port from 1 to 65535."""
    from distributed.comm import parse_address, parse_host_port

    hint = (
        "give one such as tcp://farm-head:8786 (a scheme: tcp, tls, ws, wss or ucx; a host; a port from 1 to "
        "65535), as `dask scheduler` prints it"
    )
    try:
        scheme, location = parse_address(str(address), strict=True)
        if scheme != "inproc":
            _, port = parse_host_port(location)
            if not 0 < int(port) <= 65535:
                raise ValueError(f"port {port} is out of range")
    except (ValueError, TypeError) as error:
        return f"{str(address)[:80]!r} is not a scheduler address ({error}); {hint}"
    return None


def _client(workers: int | None, scheduler: str | None, connect_timeout: str):
    from distributed import Client, LocalCluster

    if scheduler:
        problem = scheduler_address_problem(scheduler)
        if problem:
            raise FarmError(f"--scheduler: {problem}")
    try:
        if scheduler:
            return Client(scheduler, timeout=connect_timeout), None
        # One thread per worker: each process renders with one core (set with `threads`).
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            # Workers log a heartbeat that races the cluster's close at ERROR, with a traceback;
            # a chunk's own errors come back through its future.
            silence_logs=logging.CRITICAL,
            env={"OMP_NUM_THREADS": "1"},
        )
        return Client(cluster), cluster
    except (OSError, TimeoutError, ValueError) as error:
        where = f"the scheduler at {scheduler}" if scheduler else f"a local cluster of {workers} workers"
        raise FarmError(f"cannot use {where}: {error}") from None


def _collect(
    client, pending: dict, addresses: list[str], scene_path: Path, arguments: tuple, no_worker_timeout: float = NO_WORKER_TIMEOUT
) -> tuple[list[dict], str | None]:
    """Wait for every chunk; send a chunk with failed frames again, to another worker. Stops at
    the first chunk whose write failed (cancelling the rest: a full disk fails every chunk).

    Returns:
        The chunks' results, and the first write failure's message (None when none).

    Raises:
        FarmStalled: the cluster has had no worker for ``no_worker_timeout`` seconds.
    """
    from distributed import wait

    results: list[dict] = []
    alone_since: float | None = None
    while pending:
        try:
            done = wait(list(pending), timeout=POLL_SECONDS, return_when="FIRST_COMPLETED").done
        except TimeoutError:
            done = set()
        if not done:
            if client.scheduler_info()["workers"]:
                alone_since = None
            elif alone_since is None:
                alone_since = time.monotonic()
            elif time.monotonic() - alone_since > no_worker_timeout:
                for future in pending:
                    future.cancel()
                raise FarmStalled(
                    f"the Dask cluster has had no worker for {no_worker_timeout:g} s with "
                    f"{len(pending)} chunk(s) still to render",
                    results,
                )
            continue
        for future in done:
            chunk, attempt, _ = pending.pop(future)
            try:
                result = future.result()
            except Exception as error:  # the task itself died (a killed worker, an import error)
                result = {
                    "worker": None,
                    "rendered": [],
                    "skipped": [],
                    "cache": {},
                    "seconds": {},
                    "failed": [
                        [frame, f"{type(error).__name__}: {error}".splitlines()[0]] for frame in range(chunk[0], chunk[1] + 1)
                    ],
                }
            if result.get("output_error"):
                results.append(result)
                for other in pending:
                    other.cancel()
                return results, result["output_error"]
            if result["failed"] and attempt < ATTEMPTS:
                live = sorted(client.scheduler_info()["workers"]) or addresses  # workers come and go on a farm
                others = [a for a in live if a != result["worker"]] or None
                # Another worker as a preference, not a pin: a pinned retry would wait forever if that
                # worker were lost, so Dask may still run it where it failed (work stealing, when the
                # failed worker is idle first and the other busy).
                retry = client.submit(
                    render_chunk,
                    str(Path(scene_path).absolute()),
                    *chunk,
                    *arguments,
                    pure=False,
                    workers=others,
                    allow_other_workers=True,
                )
                pending[retry] = (chunk, attempt + 1, result["worker"])
                result = {**result, "failed": []}  # the retry reports what is still failing
            results.append(result)
    return results, None


def _summary(
    scene,
    frames: tuple[int, int],
    out_dir: Path,
    variant: str,
    results: list[dict],
    preparation: CacheStats,
    prepare_seconds: float,
    total_seconds: float,
) -> SequenceSummary:
    stats = CacheStats()
    stats.merge(preparation.as_dict())
    rendered: set[int] = set()
    skipped: set[int] = set()
    failed: dict[int, str] = {}
    seconds: dict[str, float] = {}
    kernels: dict = {"launched": 0, "compiled": 0, "from_disk": 0, "compiled_at": []}
    for result in results:
        for name in kernels:
            kernels[name] += result.get("kernels", {}).get(name, [] if name == "compiled_at" else 0)
        stats.merge(result["cache"])
        rendered.update(result["rendered"])
        skipped.update(result["skipped"])
        for frame, message in result["failed"]:
            failed[int(frame)] = message
        for name, value in result["seconds"].items():
            seconds[name] = seconds.get(name, 0.0) + value
    skipped -= rendered  # a retried chunk skips the frames its first attempt rendered
    numbers = range(frames[0], frames[1] + 1)
    paths = tuple(output_path(scene, out_dir, n) for n in numbers if n not in failed)
    return SequenceSummary(
        paths,
        variant,
        prepare_seconds + seconds.get("prepare", 0.0),
        seconds.get("geometry", 0.0),
        seconds.get("render", 0.0),
        seconds.get("denoise", 0.0),
        seconds.get("write", 0.0),
        total_seconds,
        tuple(sorted(rendered)),
        tuple(sorted(skipped)),
        tuple(sorted(failed.items())),
        stats.as_dict(),
        Path(out_dir),
        build_seconds=seconds.get("scene_build", 0.0),  # each worker builds its own scene
        update_seconds=seconds.get("mesh_update", 0.0),
        jit_seconds=seconds.get("jit_compile", 0.0),
        kernels={**kernels, "compiled_at": sorted(kernels["compiled_at"])},
    )
