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
