"""Which Mitsuba variant works on this machine, found without importing Mitsuba here.

Each variant is probed in a subprocess: Dr.Jit's LLVM backend aborts the whole process on the
image's default LLVM 15, so a probe that dies must not take crackle with it. Kept apart from
:mod:`pipeline.render.mitsuba_backend` so that a command which renders nothing (a rerun whose
frames are all up to date) does not pay for importing Mitsuba.

A probe costs 0.5-1.1 s of subprocesses (issue 34), so its verdict is kept in
``$XDG_CACHE_HOME/crackle-variants.json`` (``~/.cache`` by default; ``CRACKLE_VARIANT_CACHE``
names another file, ``off`` keeps none) under a key of everything that decides it: the
interpreter, the versions of mitsuba and drjit, the LLVM library Dr.Jit will load, the NVIDIA
driver and the visible devices. A change of any of them probes again.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import sys
import warnings
from importlib import metadata
from pathlib import Path

from pipeline.atomic import write_atomically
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


def verdict_file() -> Path | None:
    """Where probe verdicts are kept (None: nowhere, ``CRACKLE_VARIANT_CACHE=off``)."""
    named = os.environ.get("CRACKLE_VARIANT_CACHE")
    if named:
        return None if named.lower() == "off" else Path(named)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    # Beside the stage cache's folder, never in it: that folder holds crackle's entries only.
    return Path(base) / "crackle-variants.json"


def _file_identity(path: str | None) -> str:
    if not path:
        return "-"
    try:
        stat = os.stat(path)
    except OSError:
        return f"{path}:absent"
    return f"{path}:{stat.st_size}:{int(stat.st_mtime)}"


def machine_key() -> str:
    """A digest of everything a variant's verdict depends on (see the module docstring)."""
    versions = []
    for package in ("mitsuba", "drjit"):
        try:
            versions.append(f"{package}={metadata.version(package)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{package}=absent")
    try:
        driver = Path("/proc/driver/nvidia/version").read_text(errors="replace")
    except OSError:
        driver = "no nvidia driver"
    parts = [
        sys.executable,
        sys.version,
        platform.machine(),
        platform.node(),
        *versions,
        _file_identity(llvm_environment().get("DRJIT_LIBLLVM_PATH")),
        driver,
        os.environ.get("CUDA_VISIBLE_DEVICES", "-"),
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:24]


def _read_verdicts(path: Path) -> dict:
    try:
        verdicts = json.loads(path.read_text())
    except (OSError, ValueError):  # none yet, or unreadable: probe (and write it again)
        return {}
    return verdicts if isinstance(verdicts, dict) else {}


def cached_probe(variant: str, probe=None) -> bool:
    """:func:`probe_variant` of ``variant``, answered from the verdict file when this machine's
    :func:`machine_key` probed it before; a new verdict is written there (atomically; a file
    that cannot be written only costs the next command a probe)."""
    probe = probe or probe_variant
    path = verdict_file()
    if path is None:
        return bool(probe(variant))
    key = machine_key()
    verdicts = _read_verdicts(path)
    known = verdicts.get(key, {})
    if isinstance(known, dict) and isinstance(known.get(variant), bool):
        return known[variant]
    works = probe(variant)
    if works is None:  # timed out (a loaded machine): no verdict to keep
        return False
    # Only this machine's verdicts are kept: the other keys are other libraries' or drivers'.
    entry = {**(known if isinstance(known, dict) else {}), variant: works}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomically(path, json.dumps({key: entry}, indent=1, sort_keys=True) + "\n")
    except OSError:
        pass
    return works


def probe_variant(variant: str, timeout: float = 120.0) -> bool | None:
    """Whether ``variant`` works here, tried in a subprocess (an LLVM abort kills only the probe);
    None when the probe ran out of ``timeout`` seconds (no verdict: it is not kept)."""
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
        return None
    return result.returncode == 0 and result.stdout.strip().endswith("ok")


def choose_variant(requested: str = "auto") -> str:
    """The variant to render with: ``requested``, or the first of :data:`PREFERENCE` that works."""
    if requested != "auto":
        if not cached_probe(requested):
            raise RenderError(
                f"the Mitsuba variant {requested!r} does not work on this machine; "
                "use --variant auto (or install libllvm19 for llvm_ad_rgb)"
            )
        return requested
    for variant in PREFERENCE:
        if cached_probe(variant):
            if variant == "scalar_rgb":
                warnings.warn(
                    "neither cuda_ad_rgb nor llvm_ad_rgb works here; rendering with scalar_rgb, about 4x slower "
                    "(install libllvm19 for llvm_ad_rgb)",
                    stacklevel=2,
                )
            return variant
    raise RenderError("no Mitsuba variant works on this machine (tried " + ", ".join(PREFERENCE) + ")")
