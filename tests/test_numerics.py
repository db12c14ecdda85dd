"""numerics = "portable": the run restarts itself with the pins, records them, and gives the
same numbers when another CPU's kernels stand in (the libraries read the pins at load time,
so every check runs the real CLI in a fresh process)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from etgl_cli import numerics

ETGL = [sys.executable, "-m", "etgl_cli"]
# 4k frames: enough for capping MKL at SSE4.2 to change a native run's numbers (measured)
TINY = ["train", "--env", "umaze", "--frames", "4000", "--eval-every", "4000", "--quiet"]
TINY += ["--set", "schedule.warmup=1000", "--set", "schedule.checkpoint_every=4000"]


def _train(out: Path, *extra: str, env: dict[str, str] | None = None) -> dict:
    clean = {k: v for k, v in os.environ.items() if k not in numerics.PORTABLE_ENV}
    clean.pop(numerics.REQUEST_VAR, None)
    done = subprocess.run(
        [*ETGL, *TINY, "--out", str(out), *extra],
        env={**clean, **(env or {})},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads((out / "run.json").read_text())


@pytest.fixture(scope="module")
def portable_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("portable") / "run"
    _train(out, "--set", "numerics=portable")
    return out


def test_portable_run_restarts_with_the_pins_and_records_them(portable_run):
    status = json.loads((portable_run / "run.json").read_text())
    assert status["machine"]["numerics"] == "portable"
    assert status["machine"]["torch_cpu_capability"] == "DEFAULT"  # ATen's scalar kernels
    assert 'numerics = "portable"' in (portable_run / "config.toml").read_text()


def test_native_run_records_this_machines_kernels(tmp_path):
    import torch

    status = _train(tmp_path / "run", "--frames", "1500", "--eval-every", "1500")
    assert status["machine"]["numerics"] == "native"
    if "ATEN_CPU_CAPABILITY" not in os.environ:  # as this process's torch chose them
        assert status["machine"]["torch_cpu_capability"] == torch.backends.cpu.get_cpu_capability()


@pytest.mark.parametrize(
    "stand_in",
    [
        {"MKL_ENABLE_INSTRUCTIONS": "SSE4_2"},  # not pinned: MKL_CBWR must make it not matter
        {"OPENBLAS_CORETYPE": "Haswell", "ATEN_CPU_CAPABILITY": "avx2"},  # the pins override
    ],
    ids=["mkl-sse42", "openblas-haswell-aten-avx2"],
)
def test_portable_numbers_do_not_depend_on_the_kernels_available(tmp_path, portable_run, stand_in):
    _train(tmp_path / "b", "--set", "numerics=portable", env=stand_in)
    for name in ("episodes.csv", "metrics.csv"):
        a = (portable_run / name).read_text().splitlines()
        b = (tmp_path / "b" / name).read_text().splitlines()
        if name == "metrics.csv":  # every column but the timings
            header = a[0].split(",")
            keep = [i for i, col in enumerate(header) if col not in ("fps", "wall_s")]
            a = [[row.split(",")[i] for i in keep] for row in a]
            b = [[row.split(",")[i] for i in keep] for row in b]
        assert a == b, f"{name} differs under {stand_in}"


def test_require_asks_for_a_restart_only_where_portable_is_missing(monkeypatch):
    monkeypatch.setattr(numerics, "_ACTIVE", False)
    numerics.require("native")
    with pytest.raises(numerics.RestartWithPortableNumerics):
        numerics.require("portable")
    argv, env = numerics.restart_command()
    assert argv[:3] == [sys.executable, "-m", "etgl_cli"]
    assert env[numerics.REQUEST_VAR] == "portable"
    assert all(env[k] == v for k, v in numerics.PORTABLE_ENV.items())
    monkeypatch.setattr(numerics, "_ACTIVE", True)
    numerics.require("portable")
