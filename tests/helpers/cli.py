"""The ``crackle`` command line in a subprocess, as a user runs it (the shipped atlas, the test
session's stage cache from the environment)."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys

from conftest import ATLAS_ROOT


def run_crackle(
    *args: str, timeout: float | None = None, env: dict | None = None, limit_bytes: int | None = None
) -> subprocess.CompletedProcess[str]:
    """``python -m pipeline.cli ARGS``, its output captured as text.

    Args:
        timeout: seconds before the run is killed (None: no limit).
        env: variables set on top of this process's (and ``CRACKLE_ATLAS``).
        limit_bytes: no file the run writes may grow beyond this (as on a full disk: writes fail
            with EFBIG).
    """

    def limited() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return subprocess.run(
        [sys.executable, "-m", "pipeline.cli", *args],
        capture_output=True,
        text=True,
        check=False,
        env={**os.environ, "CRACKLE_ATLAS": str(ATLAS_ROOT), **(env or {})},
        timeout=timeout,
        preexec_fn=limited if limit_bytes else None,
    )
