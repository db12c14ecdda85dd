"""requirements.lock pins every dependency, within the project's ranges, and `make setup`
installs exactly those versions (a MuJoCo or numpy release changes a run's numbers)."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import tomllib
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]


def locked() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            name, _, pinned = line.partition("==")
            assert pinned, f"requirements.lock: '{line}' is not an exact pin (name==version)"
            pins[canonicalize_name(name)] = pinned
    return pins


def project_requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return [
        Requirement(r) for r in [*project["dependencies"], *project["optional-dependencies"]["dev"]]
    ]


def test_every_dependency_is_pinned_within_its_range():
    pins = locked()
    for req in project_requirements():
        name = canonicalize_name(req.name)
        if name == "torch":  # pinned by the Makefile (TORCH_PIN, the CPU build), not the lock
            assert "torch" not in pins
            continue
        assert name in pins, f"{req.name} is a dependency but not in requirements.lock (make lock)"
        assert req.specifier.contains(pins[name], prereleases=True), (
            f"requirements.lock pins {req.name}=={pins[name]}, outside pyproject's '{req}'"
        )


def test_the_installed_dependencies_are_the_locked_versions():
    pins = locked()
    for req in project_requirements():
        name = canonicalize_name(req.name)
        if name == "torch":
            continue
        try:
            installed = version(req.name)
        except PackageNotFoundError:
            installed = None
        assert installed == pins[name], (
            f"{req.name} {installed} is installed where requirements.lock has {pins[name]}: "
            "set the environment up with `make setup`"
        )


STUB_PYTHON3 = """#!/bin/sh
# python3 -m venv DIR: a venv whose python answers pip install (nothing) and pip freeze.
mkdir -p "$3/bin"
cat > "$3/bin/python" <<'STUB'
#!/bin/sh
case "$3" in
  install) echo "$0 $*" >> "$LOCK_LOG" ;;
  freeze) [ -n "$FREEZE_FAILS" ] && exit 3; printf 'numpy==9.9\\ntorch==2.13.0\\n' ;;
esac
STUB
chmod +x "$3/bin/python"
"""


def _make_lock(tmp_path: Path, **env: str):
    """``make lock`` in a copy of the Makefile and lock, with a stub python3 (no network)."""
    import os
    import shutil
    import subprocess

    work, stubs, scratch = tmp_path / "work", tmp_path / "bin", tmp_path / "scratch"
    for folder in (work, stubs, scratch):
        folder.mkdir()
    shutil.copy(ROOT / "Makefile", work)
    (work / "requirements.lock").write_text("# pinned\nnumpy==1.0\n")
    (stubs / "python3").write_text(STUB_PYTHON3)
    (stubs / "python3").chmod(0o755)
    env = {**os.environ, "PATH": f"{stubs}:{os.environ['PATH']}", "TMPDIR": str(scratch), **env}
    env["LOCK_LOG"] = str(tmp_path / "log")
    done = subprocess.run(["make", "-s", "lock"], cwd=work, env=env, capture_output=True)
    return done, work, scratch


def test_make_lock_builds_in_a_fresh_scratch_folder_and_removes_it(tmp_path: Path) -> None:
    done, work, scratch = _make_lock(tmp_path)
    assert done.returncode == 0, done.stderr
    assert (work / "requirements.lock").read_text() == "# pinned\nnumpy==9.9\n"
    venvs = {line.split("/bin/python")[0] for line in (tmp_path / "log").read_text().split("\n")}
    (venv,) = venvs - {""}
    assert Path(venv).parent == scratch and Path(venv).name.startswith("etgl-lock.")
    assert list(scratch.iterdir()) == [], "the scratch venv is left behind"
    assert sorted(p.name for p in work.iterdir()) == ["Makefile", "requirements.lock"]


def test_a_failed_make_lock_keeps_the_lock_and_removes_its_scratch(tmp_path: Path) -> None:
    done, work, scratch = _make_lock(tmp_path, FREEZE_FAILS="1")
    assert done.returncode != 0
    assert (work / "requirements.lock").read_text() == "# pinned\nnumpy==1.0\n"
    assert list(scratch.iterdir()) == []
    assert sorted(p.name for p in work.iterdir()) == ["Makefile", "requirements.lock"]
