"""Which Mitsuba variant works on this machine, found without importing Mitsuba here.

Each variant is probed in a subprocess: Dr.Jit's LLVM backend aborts the whole process on the
image's default LLVM 15, so a probe that dies must not take crackle with it. Kept apart from
:mod:`pipeline.render.mitsuba_backend` so that a command which renders nothing (a rerun whose
frames are all up to date) does not pay for importing Mitsuba.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

from pipeline.render.backend import RenderError

LLVM19 = "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1"
PREFERENCE = ("cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb")


def llvm_environment() -> dict[str, str]:
    """The environment with ``DRJIT_LIBLLVM_PATH`` pointing at LLVM 19 when it is installed."""
    environment = dict(os.environ)
    if "DRJIT_LIBLLVM_PATH" not in environment and Path(LLVM19).exists():
        environment["DRJIT_LIBLLVM_PATH"] = LLVM19
    return environment


PROBE = (
    "import sys, mitsuba as mi, drjit as dr\n"
    "mi.set_variant(sys.argv[1])\n"
    "dr.eval(dr.minimum(mi.Float(1, 3), mi.Float(2, 0)))\n"
    "print('ok')\n"
)


def probe_variant(variant: str, timeout: float = 120.0) -> bool:
    """Whether ``variant`` works here, tried in a subprocess (an LLVM abort kills only the probe)."""
    try:
        result = subprocess.run(
            [sys.executable, "-c", PROBE, variant],
            capture_output=True,
            text=True,
            env=llvm_environment(),
            timeout=timeout,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return False
    return result.returncode == 0 and result.stdout.strip().endswith("ok")


def choose_variant(requested: str = "auto") -> str:
    """The variant to render with: ``requested``, or the first of :data:`PREFERENCE` that works."""
    if requested != "auto":
        if not probe_variant(requested):
            raise RenderError(
                f"the Mitsuba variant {requested!r} does not work on this machine; "
                "use --variant auto (or install libllvm19 for llvm_ad_rgb)"
            )
        return requested
    for variant in PREFERENCE:
        if probe_variant(variant):
            if variant == "scalar_rgb":
                warnings.warn(
                    "neither cuda_ad_rgb nor llvm_ad_rgb works here; rendering with scalar_rgb, about 4x slower "
                    "(install libllvm19 for llvm_ad_rgb)",
                    stacklevel=2,
                )
            return variant
    raise RenderError("no Mitsuba variant works on this machine (tried " + ", ".join(PREFERENCE) + ")")
