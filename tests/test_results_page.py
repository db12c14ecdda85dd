"""docs/results.md (and the README's main-job block) is what the committed results/ gives.

`make results` (benchmarks/results_page.py) rewrites the page's generated blocks and figures
from results/ alone; these tests regenerate them and fail on any difference, so a page edited
by hand, a figure not redrawn or a run changed without `make results` fails CI. They also read
every seed row of the page back against its run's summary.json.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import shutil
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def load_results_page():
    spec = importlib.util.spec_from_file_location(
        "results_page", ROOT / "benchmarks/results_page.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["results_page"] = module
    spec.loader.exec_module(module)
    return module


rp = load_results_page()


@pytest.fixture(scope="module")
def page():
    return rp.render()


def test_the_committed_page_is_what_results_gives(page) -> None:
    assert rp.differences(page) == [], (
        "docs/results.md, README.md or docs/img/results/ differ from what results/ gives: run "
        "`make results` and commit what it writes"
    )


def block(text: str, name: str, view: str) -> str:
    found = [m["body"] for m in rp.BLOCK.finditer(text) if (m["name"], m["view"]) == (name, view)]
    assert found, f"no '{name} {view}' block"
    return found[0]


def table(body: str) -> list[list[str]]:
    """The first Markdown table of a block: its rows' cells."""
    lines = body.splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith("| ")), len(lines))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("| "):
            break
        rows.append([cell.strip() for cell in line.strip("|").split("|")])
    return rows


def test_each_seed_row_is_its_runs_summary() -> None:
    text = (ROOT / "docs/results.md").read_text()
    rows = table(block(text, "main-job", "table"))
    folder = ROOT / "results/main-job"
    finished = sorted(int(p.name[1:]) for p in folder.iterdir() if (p / "summary.json").is_file())
    assert [int(r[0]) for r in rows] == finished
    for seed, final, best, _first, frames, *_ in rows:
        summary = json.loads((folder / f"s{seed}" / "summary.json").read_text())
        assert float(final) == round(summary["final_success"], 2)
        assert float(best) == round(summary["best_success"], 2)
        assert int(frames.replace(",", "")) == summary["frames"]


def test_a_changed_run_changes_the_page(tmp_path: Path, monkeypatch) -> None:
    """The check is not blind: the authors' U-maze curves with one value changed give
    another table than the committed one."""
    for part in ("docs/results.md", "README.md", "results/authors-umaze-etgl-model"):
        target = tmp_path / part
        target.parent.mkdir(parents=True, exist_ok=True)
        copy = shutil.copytree if (ROOT / part).is_dir() else shutil.copyfile
        copy(ROOT / part, target)
    curves = tmp_path / "results/authors-umaze-etgl-model/curves.csv"
    rows = list(csv.reader(curves.open()))
    at_1m = next(i for i, r in enumerate(rows[1:], 1) if int(r[0]) >= 1_000_000)
    rows[at_1m][1] = "0" if rows[at_1m][1] != "0" else "1"
    with curves.open("w", newline="") as handle:
        csv.writer(handle).writerows(rows)
    monkeypatch.setattr(rp, "ROOT", tmp_path)
    text = "<!-- results: authors-umaze-etgl-model table -->\n<!-- /results -->\n"
    changed = block(
        rp.render_text(rp.Page(), Path("docs/results.md"), text),
        "authors-umaze-etgl-model",
        "table",
    )
    committed = block((ROOT / "docs/results.md").read_text(), "authors-umaze-etgl-model", "table")
    assert changed != committed


def test_import_keeps_the_small_files_of_finished_runs_only(tmp_path: Path) -> None:
    source = tmp_path / "runs"
    for seed, status in ((0, "finished"), (1, "running")):
        run = source / f"s{seed}"
        run.mkdir(parents=True)
        (run / "run.json").write_text(json.dumps({"status": status}))
        (run / "config.toml").write_text("seed = 0\n")
        (run / "metrics.csv").write_text("frames,eval_success\n1000,0.5\n")
        (run / "checkpoint.pt").write_bytes(b"x" * 1000)
        (run / "best.pt").write_bytes(b"x" * 1000)
        with (run / "episodes.csv").open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["episode", "frames", "return", "success", "final_x", "final_y"])
            writer.writerows([k, 10 * k, -1.0, 0, k, -k] for k in range(1, 1001))
    (source / "s0" / "summary.json").write_text(json.dumps({"frames": 1000}))
    (source / "s0.cpu_s").write_text("12.5\n")
    copied, skipped = rp.import_runs(source, tmp_path / "results/x", points=200)
    assert (copied, skipped) == (1, [source / "s1"])
    kept = tmp_path / "results/x/s0"
    assert sorted(p.name for p in kept.iterdir()) == [
        "config.toml",
        "cpu_seconds.txt",
        "episodes.csv",
        "metrics.csv",
        "run.json",
        "summary.json",
    ]
    episodes = list(csv.DictReader((kept / "episodes.csv").open()))
    assert len(episodes) == 200 and list(episodes[0]) == list(rp.EPISODE_COLUMNS)
    assert (episodes[0]["episode"], episodes[-1]["episode"]) == ("1", "1000")


def test_the_main_jobs_figures_and_table_say_its_settings_not_an_unrecorded_protocol() -> None:
    """Its runs are etgl train runs (benchmarks/seeds_table.py), which no sweep plan labels
    with a protocol: the titles say the schedule their config.toml files hold."""
    from etgl_cli.experiments.plot import curves_figure

    said = "the runs' own settings: 600,000 frames, evaluation every 25,000 frames (20 episodes)"
    assert f"umaze: {said}" in (ROOT / "docs/results.md").read_text()
    figure = curves_figure(rp.load_experiment("main-job").runs, "success", backend="numpy")
    titles = [ax.get_title() for ax in figure.axes]
    assert f"umaze: {said}" in titles and not any("not recorded" in t for t in titles)
    foot = " ".join(" ".join(t.get_text().split()) for t in figure.texts)
    assert "warm-up 20,000, evaluation every 25,000 frames (20 episodes, target actor)" in foot
