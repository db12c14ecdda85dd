"""Numerics: ``native`` (each library picks its kernels for this CPU) or ``portable`` (pinned).

torch's ATen, MKL, OpenBLAS (numpy's BLAS: acting) and numpy's own loops choose kernels by
instruction set, so one seed gives another trajectory on another CPU. ``portable`` pins all
four to code paths every x86-64-v2 CPU runs (docs/concepts.md#numerics has what was measured
and what it cannot cover).

The libraries read these variables once, when they load, so the pins must be in the
environment before numpy and torch are imported: ``etgl_cli/__init__.py`` applies them when
``ETGL_NUMERICS=portable`` is set, and a command whose config asks for ``portable`` in a
process that started without them restarts itself with it (``RestartWithPortableNumerics``).
"""

from __future__ import annotations

import os
import sys
from typing import Literal

NumericsName = Literal["native", "portable"]

PORTABLE_ENV = {
    "ATEN_CPU_CAPABILITY": "default",  # torch's scalar kernels, not AVX2/AVX-512
    "MKL_CBWR": "COMPATIBLE",  # MKL's conditional numerical reproducibility, any x86 CPU
    "OPENBLAS_CORETYPE": "Prescott",  # OpenBLAS's SSE3 kernels, on every x86-64 CPU
    "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4",  # numpy's own loops at its x86-64-v2 baseline
}
REQUEST_VAR = "ETGL_NUMERICS"

NUMERICS_TEXT = (
    "native: torch, MKL, OpenBLAS and numpy choose kernels for this CPU (fastest; a seed's "
    "numbers are this machine's); portable: all four pinned to one code path, so the same "
    "config and seed give the same numbers on any x86-64 CPU with the same library versions "
    "(requirements.lock), at a measured cost in speed (docs/concepts.md#numerics)."
)


def _pinned() -> bool:
    return all(os.environ.get(key) == value for key, value in PORTABLE_ENV.items())


class RestartWithPortableNumerics(Exception):  # a request to restart, not an error
    """The config asks for portable numerics, which this process did not start with."""


_INHERITED = _pinned()
_LOADED_BEFORE = any(name in sys.modules for name in ("numpy", "torch"))


def apply_requested() -> None:
    """Pin the environment when ETGL_NUMERICS=portable (before numpy and torch load)."""
    global _ACTIVE
    if os.environ.get(REQUEST_VAR) == "portable" and not _LOADED_BEFORE:
        os.environ.update(PORTABLE_ENV)
    _ACTIVE = _INHERITED or (_pinned() and not _LOADED_BEFORE)


_ACTIVE = _INHERITED


def active() -> NumericsName:
    """What this process runs with: ``portable`` only if the pins were in place in time."""
    return "portable" if _ACTIVE else "native"


def require(numerics: NumericsName) -> None:
    """Raise ``RestartWithPortableNumerics`` where the config needs what this process lacks."""
    if numerics == "portable" and not _ACTIVE:
        raise RestartWithPortableNumerics(
            "This config asks for numerics = 'portable', which a process must start with: "
            f"set {REQUEST_VAR}=portable in its environment before Python starts (etgl's "
            "commands restart themselves with it)."
        )


def restart_command() -> tuple[list[str], dict[str, str]]:
    """This command again, as a fresh process that starts with the pins."""
    argv = [sys.executable, "-m", "etgl_cli", *sys.argv[1:]]
    return argv, {**os.environ, REQUEST_VAR: "portable", **PORTABLE_ENV}


def machine() -> dict[str, str]:
    """What a run's numbers depend on besides its config: the CPU and the kernels in use."""
    import platform

    import torch

    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            names = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        cpu = names[0] if names else cpu
    except OSError:
        pass
    return {
        "cpu": cpu,
        "torch_cpu_capability": str(torch.backends.cpu.get_cpu_capability()),
        "numerics": active(),
    }
