"""The suite's own footprint: a passing test's tmp_path is removed when it ends, so the
thousands of run folders and checkpoints the suite writes never fill a CI machine's disk
(they did once: every test after the disk filled failed with "No space left on device")."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import tomllib

pytest_plugins = ["pytester"]

ROOT = Path(__file__).resolve().parents[1]


def _retention_settings() -> dict[str, object]:
    options = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]
    ini = options["ini_options"]
    return {k: v for k, v in ini.items() if k.startswith("tmp_path_retention")}


def test_the_suite_keeps_only_the_folders_of_failed_tests(pytester: pytest.Pytester) -> None:
    settings = _retention_settings()
    assert settings, "pyproject.toml sets no tmp_path_retention_* for the suite"
    lines = "\n".join(f"{k} = {json.dumps(v)}" for k, v in settings.items())
    pytester.makepyprojecttoml(f"[tool.pytest.ini_options]\n{lines}\n")
    pytester.makepyfile(
        """
        def test_passes(tmp_path):
            (tmp_path / "checkpoint.pt").write_bytes(b"x" * 1000)

        def test_fails(tmp_path):
            (tmp_path / "checkpoint.pt").write_bytes(b"x" * 1000)
            assert False
        """
    )
    base = pytester.path / "base"
    result = pytester.runpytest("-p", "no:cacheprovider", f"--basetemp={base}")
    result.assert_outcomes(passed=1, failed=1)
    left = sorted(p.name for p in base.iterdir() if p.is_dir() and not p.is_symlink())
    assert left == ["test_fails0"]
