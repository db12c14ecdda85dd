"""The package's shape: the core's import graph has no circle, and the core never imports the
built-in plugins (they register through entry points, exactly as a third-party package)."""

from __future__ import annotations

import ast
from pathlib import Path

CORE = Path(__file__).resolve().parents[1] / "etgl_cli"


def _module_name(path: Path) -> str:
    parts = path.relative_to(CORE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(root: Path = CORE) -> dict[str, set[str]]:
    """Module -> the package's modules it imports, at import time or inside a function (a
    lazy import still ties the two modules together)."""
    modules = {_module_name(p): p for p in root.rglob("*.py")}
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                # ``from pkg import sub`` imports the submodule ``sub``; ``from mod import name``
                # the module itself.
                subs = [f"{node.module}.{a.name}" for a in node.names]
                targets = [t for t in subs if t in modules] or [node.module]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            graph[name].update(t for t in targets if t in modules and t != name)
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The graph's strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_circle_finder_finds_a_circle_and_only_circles() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert circles(graph) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_the_core_has_no_import_circle() -> None:
    graph = import_graph()
    assert "etgl_cli.trial" in graph and "etgl_cli.runfolder.folder" in graph["etgl_cli.trial"]
    assert circles(graph) == []


def test_the_core_never_imports_the_built_in_plugins() -> None:
    offenders = []
    for path in CORE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            offenders += [f"{path.name}: {n}" for n in names if n.split(".")[0] == "etgl_plugins"]
    assert offenders == []


def unlisted_packages(root: Path) -> list[str]:
    """The folders of modules under ``root``'s ``package-dir`` that its pyproject.toml's
    ``packages`` leaves out: the editable install finds them, a built wheel lacks them."""
    import tomllib

    setup = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = set()
    for name, folder in setup["package-dir"].items():
        for module in (root / folder).rglob("*.py"):
            parts = module.parent.relative_to(root / folder).parts
            found.add(".".join((name, *parts)))
    return sorted(found - set(setup["packages"]))


def test_the_package_check_finds_a_folder_left_out(tmp_path: Path) -> None:
    (tmp_path / "src" / "sub").mkdir(parents=True)
    (tmp_path / "src" / "sub" / "m.py").write_text("")
    (tmp_path / "src" / "__init__.py").write_text("")
    (tmp_path / "pyproject.toml").write_text(
        '[tool.setuptools]\npackage-dir = { "pkg" = "src" }\npackages = ["pkg"]\n'
    )
    assert unlisted_packages(tmp_path) == ["pkg.sub"]


def test_every_folder_of_modules_is_an_installed_package() -> None:
    assert unlisted_packages(CORE.parent) == []


MAX_FUNCTION_LINES = 60
# Figure layout: one axis setting after another, which reads best in one place.
PLOTTING_LAYOUT = {
    "etgl_cli/experiments/plot.py": {"terminal_figure", "curves_figure"},
    "etgl_cli/experiments/coverage_figures.py": {"plot_visits"},
}


def long_functions(roots: list[Path], limit: int = MAX_FUNCTION_LINES) -> list[str]:
    """``path:line name (N lines)`` of every function longer than ``limit`` lines, docstring
    and decorators' arguments included, plotting layout excepted."""
    found = []
    for root in roots:
        for path in sorted(root.rglob("*.py")):
            relative = path.relative_to(root.parent).as_posix()
            for node in ast.walk(ast.parse(path.read_text())):
                if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    continue
                lines = (node.end_lineno or node.lineno) - node.lineno + 1
                if lines > limit and node.name not in PLOTTING_LAYOUT.get(relative, ()):
                    found.append(f"{relative}:{node.lineno} {node.name} ({lines} lines)")
    return found


def test_the_length_check_finds_a_long_function(tmp_path: Path) -> None:
    (tmp_path / "pkg").mkdir()
    body = "\n".join(f"    x{i} = {i}" for i in range(61))
    (tmp_path / "pkg" / "m.py").write_text(f"def short():\n    pass\n\n\ndef long():\n{body}\n")
    assert long_functions([tmp_path / "pkg"], 60) == ["pkg/m.py:5 long (62 lines)"]
    assert long_functions([tmp_path / "pkg"], 62) == []


def test_no_function_is_longer_than_sixty_lines_outside_plotting_layout() -> None:
    top = CORE.parent
    assert long_functions([CORE, top / "plugins", top / "examples"]) == []


MAX_MODULE_LINES = 500


def long_modules(
    roots: list[Path], limit: int = MAX_MODULE_LINES, skip: frozenset[str] = frozenset()
) -> list[str]:
    """``path (N lines)`` of every module longer than ``limit`` lines whose docstring gives no
    reason (a line ``Long because <the reason>``), ``skip`` aside."""
    import re

    reason = re.compile(r"^\s*Long because \S", re.MULTILINE)
    found = []
    for root in roots:
        for path in sorted(root.rglob("*.py")):
            relative = path.relative_to(root.parent).as_posix()
            text = path.read_text()
            lines = len(text.splitlines())
            if lines <= limit or relative in skip:
                continue
            if not reason.search(ast.get_docstring(ast.parse(text)) or ""):
                found.append(f"{relative} ({lines} lines)")
    return found


def test_the_module_length_check_finds_a_long_module_without_a_reason(tmp_path: Path) -> None:
    (tmp_path / "pkg").mkdir()
    body = "".join(f"x{i} = {i}\n" for i in range(5))
    (tmp_path / "pkg" / "short.py").write_text(body)
    (tmp_path / "pkg" / "long.py").write_text('"""A module."""\n' + body)
    (tmp_path / "pkg" / "bare.py").write_text('"""A module.\n\nLong because\n"""\n' + body)
    (tmp_path / "pkg" / "told.py").write_text(
        '"""A module.\n\nLong because its table is one list.\n"""\n' + body
    )
    assert long_modules([tmp_path / "pkg"], 5) == ["pkg/bare.py (9 lines)", "pkg/long.py (6 lines)"]
    assert long_modules([tmp_path / "pkg"], 5, frozenset({"pkg/long.py", "pkg/bare.py"})) == []
    assert long_modules([tmp_path / "pkg"], 9) == []


def test_no_module_is_longer_than_five_hundred_lines_without_a_reason() -> None:
    """One module per concept: a module past 500 lines holds two, or says why it does not."""
    top = CORE.parent
    assert long_modules([CORE, top / "plugins"]) == []


def test_env_families_are_declared_by_their_plugins_and_routed_by_name() -> None:
    import pytest

    from etgl_cli import registry
    from etgl_cli.errors import UserError

    assert registry.env_family("gym:FetchPush-v4") == ("gym", "FetchPush-v4")
    assert registry.env_family("wallmaze") is None
    assert registry.is_family(registry.get("envs", "gym").obj)  # the adapter declares it
    assert not registry.is_family(registry.get("envs", "wallmaze").obj)
    assert registry.get("envs", "gym:Any-v0").obj is registry.get("envs", "gym").obj
    for name, words in (
        ("nope:X-v0", "which no installed plugin registers; families: gym:ID"),
        ("wallmaze:X", "'wallmaze' is one environment, not a family"),
        ("gym:", "names no env of its family; write gym:ID"),
    ):
        with pytest.raises(UserError, match=words):
            registry.get("envs", name)


def _docstrings(tree: ast.AST) -> set[int]:
    """``id`` of every docstring node (module, class, function): prose, not behaviour."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                found.add(id(body[0].value))
    return found


def words_named(root: Path, words: set[str]) -> list[str]:
    """``path:line word`` for each of ``words`` that a string of the code under ``root`` holds
    as a word (a message, a comparison, a default), docstrings aside."""
    import re

    pattern = re.compile(r"(?<![\w-])(" + "|".join(map(re.escape, sorted(words))) + r")(?![\w-])")
    found = []
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text())
        prose = _docstrings(tree)
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Constant)
                and isinstance(node.value, str)
                and id(node) not in prose
            ):
                found += [
                    f"{path.relative_to(root.parent).as_posix()}:{node.lineno} {m}"
                    for m in pattern.findall(node.value)
                ]
    return found


def test_the_word_finder_finds_a_value_set_in_a_message_not_in_a_docstring(tmp_path: Path) -> None:
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "m.py").write_text(
        'def f(x):\n    """fidelity is prose here."""\n'
        "    raise ValueError(f\"{x}: 'fidelity' reproduces the figures (not fidelity-like)\")\n"
    )
    assert words_named(tmp_path / "pkg", {"fidelity"}) == ["pkg/m.py:3 fidelity"]


def test_the_core_names_no_value_set_of_a_preset() -> None:
    """Value sets (``preset_values``) are the presets' to declare; the core offers what a
    preset declares (``config.value_sets``), so a third-party preset's sets read alike."""
    from etgl_cli import registry
    from etgl_cli.config import preset_value_sets

    declared = {
        name
        for preset in registry.names("presets")
        for name in preset_value_sets(registry.get("presets", preset).obj())
    }
    assert {"fidelity", "thesis-text"} <= declared
    assert words_named(CORE, declared) == []


def explorer_options_named(root: Path) -> list[str]:
    """``path:line what`` wherever code under ``root`` reads or writes an explorer option by
    name (any but its ``name``): ``config.explorer["model"]``, ``.explorer.get("decay")``, a
    ``{"explorer": {"budget": ...}}`` literal, or a ``"explorer.epsilon"`` key; messages and
    docstrings aside."""
    found = []
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text())
        prose = _docstrings(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.JoinedStr):  # an f-string's text is a message
                prose.update(id(v) for v in node.values)
        where = path.relative_to(root.parent).as_posix()
        for node in ast.walk(tree):
            keys: list[ast.expr] = []
            if isinstance(node, ast.Subscript) and _is_explorer(node.value):
                keys = [node.slice]
            elif (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr == "get"
                and _is_explorer(node.func.value)
            ):
                keys = node.args[:1]
            elif isinstance(node, ast.Dict):
                for key, value in zip(node.keys, node.values, strict=True):
                    if isinstance(key, ast.Constant) and key.value == "explorer":
                        keys += value.keys if isinstance(value, ast.Dict) else []
            elif (
                isinstance(node, ast.Constant)
                and isinstance(node.value, str)
                and id(node) not in prose
                and node.value.startswith("explorer.")
                and node.value.removeprefix("explorer.").isidentifier()
            ):
                keys = [ast.Constant(node.value.removeprefix("explorer."))]
            for key in keys:
                if isinstance(key, ast.Constant) and key.value not in ("name", None):
                    found.append(f"{where}:{node.lineno} explorer.{key.value}")
    return sorted(found)


def _is_explorer(node: ast.expr) -> bool:
    return isinstance(node, ast.Attribute) and node.attr == "explorer"


def test_the_option_finder_finds_an_explorer_option_written_by_the_core(tmp_path: Path) -> None:
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "m.py").write_text(
        "def f(config, n):\n"
        '    """explorer.budget is prose here."""\n'
        '    owned = {"explorer.budget": "--budget", "explorer.name": "--explorers"}\n'
        '    flags = {"explorer": {"name": "x", "decay": 1.0}}\n'
        '    raise ValueError(f"set explorer.floor={n}" + config.explorer["model"])\n'
        '    return config.explorer.get("epsilon"), config.explorer["name"]\n'
    )
    assert explorer_options_named(tmp_path / "pkg") == [
        "pkg/m.py:3 explorer.budget",
        "pkg/m.py:4 explorer.decay",
        "pkg/m.py:5 explorer.model",
        "pkg/m.py:6 explorer.epsilon",
    ]


def test_the_core_reads_and_writes_no_explorer_option_by_name() -> None:
    """What a study or a label sets or reads of an explorer is the explorer's to declare
    (``protocols.SweepsBudget``, ``ExploresPurely``, ``ScalesWithFrames``, ``HasVariants``), so
    a third-party explorer enters a coverage study, the quick protocol and the labels alike."""
    assert explorer_options_named(CORE) == []
