"""Every shell command the README and docs/ show runs as written: its etgl command and each of
its flags exist (read from the typer app in-process), each benchmark script and each of its
flags exist (its argparse ``--help``), each ``make`` target exists, and a page that shows bare
``etgl`` or ``python benchmarks/...`` lines says how to put ``.venv/bin`` on PATH.

Commands are taken from ```bash blocks and from inline code that starts with ``etgl``,
``.venv/bin/etgl``, ``.venv-metaworld/bin/etgl``, ``python benchmarks/...`` (or a venv's
python) or ``make``. Placeholders (``DIR``, ``<run>``, ``[--set ...]``) are not checked.
"""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [
    ROOT / "README.md",
    *sorted((ROOT / "docs").glob("*.md")),
    ROOT / "results/README.md",
    ROOT / "examples/README.md",
]
ACTIVATE = "source .venv/bin/activate"
FENCE = re.compile(r"^```(?:bash|sh|shell|console)\n(.*?)^```", re.S | re.M)
INLINE = re.compile(r"`([^`\n]+(?:\n[^`\n]+)?)`")  # a code span may wrap onto a second line
STARTS = re.compile(
    r"^(?:(?:\.venv(?:-metaworld)?/bin/)?etgl\b|(?:\.venv(?:-metaworld)?/bin/)?python3? "
    r"(?:-m cProfile .* )?benchmarks/|make [a-z])"
)
SEPARATORS = {"&&", "||", "|", ";"}


def fenced_lines(text: str) -> list[str]:
    """The commands of ```bash blocks: continuation lines joined, comments kept for shlex."""
    out = []
    for block in FENCE.findall(text):
        out += [line.strip() for line in block.replace("\\\n", " ").splitlines() if line.strip()]
    return out


def inline_commands(text: str) -> list[str]:
    outside = FENCE.sub("", text)
    spans = (" ".join(span.split()) for span in INLINE.findall(outside))
    return [span for span in spans if STARTS.match(span)]


def segments(line: str) -> list[list[str]]:
    """The simple commands of one shell line (split at &&, ||, | and ;)."""
    tokens = shlex.split(line, comments=True)
    out: list[list[str]] = [[]]
    for token in tokens:
        if token in SEPARATORS:
            out.append([])
        else:
            out[-1].append(token)
    return [segment for segment in out if segment]


def placeholder(token: str) -> bool:
    return token.isupper() or "<" in token or token.startswith(("[", "{")) or token in ("...", "…")


def flags_of(tokens: list[str]) -> list[str]:
    """The --flags (and -x) of a command's own tokens, placeholders' brackets stripped."""
    out = []
    for token in tokens:
        token = token.strip("[]")
        if token == "--":
            break
        if re.match(r"^--?[A-Za-z]", token):
            out.append(token.split("=")[0])
    return out


# --------------------------------------------------------------------------- etgl


@cache
def etgl_app():
    import typer

    from etgl_cli.cli import app

    return typer.main.get_command(app)


def check_etgl(tokens: list[str]) -> list[str]:
    command = etgl_app()  # typer's own click: a group is what has subcommands
    words = tokens[1:]
    path = ["etgl"]
    while hasattr(command, "get_command") and words and not words[0].startswith("-"):
        if placeholder(words[0]):
            return []  # `etgl COMMAND --help`: any command
        sub = command.get_command(command.context_class(command), words[0])
        if sub is None:
            return [f"`{' '.join(path)}` has no command '{words[0]}'"]
        command, path, words = sub, [*path, words[0]], words[1:]
    known = {opt for p in command.params for opt in [*p.opts, *p.secondary_opts]}
    known.add("--help")
    return [
        f"`{' '.join(path)}` has no option {flag}" for flag in flags_of(words) if flag not in known
    ]


# --------------------------------------------------------------------------- benchmarks


HELP_PROBE = r"""
import contextlib, io, json, runpy, sys
sys.path[:0] = ["benchmarks", "tests"]
out = {}
for script, sub in json.loads(sys.argv[1]):
    sys.argv = [script, *([sub] if sub else []), "--help"]
    text = io.StringIO()
    try:
        with contextlib.redirect_stdout(text):
            runpy.run_path(script, run_name="__main__")
        code = "no SystemExit"
    except SystemExit as stop:
        code = stop.code
    out[f"{script} {sub or ''}".strip()] = [code, text.getvalue()]
print(json.dumps(out))
"""


def benchmark_calls(lines: list[str]) -> list[tuple[str, list[str]]]:
    calls = []
    for line in lines:
        for tokens in segments(line):
            at = next((i for i, t in enumerate(tokens) if t.startswith("benchmarks/")), None)
            if at is not None and tokens[at].endswith(".py"):
                calls.append((tokens[at], tokens[at + 1 :]))
    return calls


def subcommand(args: list[str]) -> str | None:
    return args[0] if args and re.match(r"^[a-z]+$", args[0]) else None


@pytest.fixture(scope="module")
def benchmark_help(all_lines: list[str]) -> dict[str, list]:
    """Each benchmark's (and subcommand's) --help, in one process of its own."""
    wanted = sorted({(s, subcommand(a)) for s, a in benchmark_calls(all_lines)}, key=str)
    wanted += [(s, None) for s, sub in wanted if sub]  # a subcommand's parent parses too
    present = sorted({(s, sub) for s, sub in wanted if (ROOT / s).is_file()}, key=str)
    done = subprocess.run(
        [sys.executable, "-c", HELP_PROBE, json.dumps(present)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------------------- the pages


def page_lines(page: Path) -> list[str]:
    text = page.read_text()
    return fenced_lines(text) + inline_commands(text)


@pytest.fixture(scope="module")
def all_lines() -> list[str]:
    return [line for page in PAGES for line in page_lines(page)]


def test_the_pages_show_commands_at_all(all_lines: list[str]) -> None:
    """The extraction finds the README's commands (a broken pattern would check nothing)."""
    readme = page_lines(ROOT / "README.md")
    assert any(line.startswith("make train") for line in readme)
    assert any(line.startswith("etgl train") for line in readme)
    assert len(all_lines) > 100


def etgl_problems(page: Path, check) -> list[str]:
    """``check(tokens)`` of every etgl command the page shows, each problem with its line."""
    problems = []
    for line in page_lines(page):
        for tokens in segments(line):
            at = next((i for i, t in enumerate(tokens) if Path(t).name == "etgl"), None)
            if at is not None:
                where = f"{page.relative_to(ROOT)}: {line}"
                problems += [f"{where}\n    {p}" for p in check(tokens[at:])]
    return problems


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_etgl_command_and_flag_exists(page: Path) -> None:
    problems = etgl_problems(page, check_etgl)
    assert not problems, "\n".join(problems)


SWEEP_COMMANDS = ("coverage", "compare", "ablate")


def seeds_problems(tokens: list[str]) -> list[str]:
    """``--seeds`` of an etgl command as the command reads it: seeds (``0..9``, ``0,3,5``;
    in a sweep 0..N-1, never one number, which once meant a count there)."""
    from etgl_cli.errors import UserError
    from etgl_cli.options import parse_seeds, sweep_seed_count

    words = [t for t in tokens[1:] if not t.startswith("-")]
    sweep = bool(words) and words[0] in SWEEP_COMMANDS
    problems = []
    for at, token in enumerate(tokens[:-1]):
        value = tokens[at + 1]
        if token != "--seeds" or placeholder(value):
            continue
        try:
            sweep_seed_count(value, None) if sweep else parse_seeds(value)
        except UserError as err:
            problems.append(str(err))
    return problems


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_seeds_value_is_read_as_the_command_reads_it(page: Path) -> None:
    problems = etgl_problems(page, seeds_problems)
    assert not problems, "\n".join(problems)


def test_every_benchmark_and_flag_exists(all_lines: list[str], benchmark_help) -> None:
    problems = []
    for script, args in benchmark_calls(all_lines):
        if not (ROOT / script).is_file():
            problems.append(f"{script} does not exist")
            continue
        sub = subcommand(args)
        key = f"{script} {sub}" if sub else script
        code, text = benchmark_help[key]
        if code != 0:
            problems.append(f"`{key} --help` exited {code}")
            continue
        known = set(re.findall(r"--?[A-Za-z][\w-]*", text)) | {"--help"}
        problems += [f"{key}: no option {flag}" for flag in flags_of(args) if flag not in known]
    assert not problems, "\n".join(problems)


def test_every_make_target_exists(all_lines: list[str]) -> None:
    targets = set(re.findall(r"^([a-z][\w-]*):", (ROOT / "Makefile").read_text(), re.M))
    problems = []
    for line in all_lines:
        for tokens in segments(line):
            if tokens[0] == "make":
                wanted = [t for t in tokens[1:] if not t.startswith("-") and "=" not in t]
                problems += [f"{line}: no make target '{t}'" for t in wanted if t not in targets]
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_a_page_with_bare_commands_says_how_to_put_the_venv_on_path(page: Path) -> None:
    bare = [
        line
        for line in page_lines(page)
        for tokens in segments(line)
        if tokens[0] == "etgl" or tokens[0] in ("python", "python3")
    ]
    if bare:
        assert ACTIVATE in page.read_text(), (
            f"{page.relative_to(ROOT)} shows `{bare[0]}` but never says `{ACTIVATE}`: without it "
            "`etgl` is not found and a bare `python benchmarks/...` finds no torch"
        )


def test_the_checks_catch_a_wrong_flag_and_a_wrong_command() -> None:
    assert check_etgl(["etgl", "train", "--seed", "1"]) == []
    assert check_etgl(["etgl", "train", "--seeed", "1"]) == ["`etgl train` has no option --seeed"]
    assert check_etgl(["etgl", "trian"]) == ["`etgl` has no command 'trian'"]
    assert check_etgl(["etgl", "envs", "show", "umaze"]) == []
    assert seeds_problems(["etgl", "train", "--seeds", "3"]) == []  # seed 3
    assert seeds_problems(["etgl", "coverage", "--seeds", "0..2"]) == []
    assert "--n-seeds 3" in seeds_problems(["etgl", "coverage", "--seeds", "3"])[0]
    assert segments("a --x 1 && b | c # note") == [["a", "--x", "1"], ["b"], ["c"]]
    assert inline_commands("see `etgl train\n--seed 1` and `not a command`") == [
        "etgl train --seed 1"
    ]


LINK = re.compile(r"\]\(([^)\s]+)\)")


def anchors(page: Path) -> set[str]:
    """GitHub's heading anchors of a Markdown page (duplicates get -1, -2, ...)."""
    seen: dict[str, int] = {}
    out = set()
    text = FENCE.sub("", page.read_text())
    for heading in re.findall(r"^#+ (.+)$", text, re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        out.add(slug if count == 0 else f"{slug}-{count}")
    return out


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_and_anchor_resolves(page: Path) -> None:
    """A number links to where it was measured: each link must land on a file and heading."""
    problems = []
    for target in LINK.findall(FENCE.sub("", page.read_text())):
        if re.match(r"^[a-z]+:", target):
            continue  # https:, mailto:
        path, _, anchor = target.partition("#")
        resolved = (page.parent / path).resolve() if path else page
        if not resolved.exists():
            problems.append(f"{target}: no such file")
        elif anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
            problems.append(f"{target}: no heading '#{anchor}' in {resolved.name}")
    assert not problems, "\n".join(problems)
