"""etgl evaluate and the Python API: a run's trained agent, over many episodes, read-only."""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import etgl_cli as etgl
from conftest import offscreen_gl_missing
from etgl_cli import video
from etgl_cli.build import build_components
from etgl_cli.cli import app
from etgl_cli.component_state import restore_checkpoint
from etgl_cli.errors import UserError
from etgl_cli.experiments.agent_evaluation import wilson_interval
from etgl_cli.runfolder.checkpoints import load_checkpoint
from etgl_cli.runfolder.lock import RunLock

runner = CliRunner()
TINY = [
    "schedule.warmup=200",
    "schedule.eval_every=300",
    "schedule.eval_episodes=2",
    "schedule.updates_per_episode=2",
    "schedule.batch_size=16",
    "buffer.capacity=2000",
]


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("evaluate") / "run"
    config = etgl.make_config(env="wallmaze", preset="ddpg", frames=600, seed=3, sets=TINY)
    result = etgl.train(config, run_dir)
    assert result.frames >= 600
    return run_dir


@pytest.mark.parametrize(
    ("successes", "n", "low", "high"),
    [
        # By hand (z = 1.959964): p = 0.1, z^2 / n = 0.038415; centre (0.1 + 0.019207) /
        # 1.038415 = 0.114797, half z sqrt(0.0009 + 0.0000960) / 1.038415 = 0.059568.
        (10, 100, 0.055229, 0.174366),
        (0, 20, 0.0, 0.161125),  # 3.8415 / 23.8415: the interval is not [0, 0] at 0 of 20
        (20, 20, 0.838875, 1.0),
    ],
)
def test_wilson_interval_by_hand(successes: int, n: int, low: float, high: float) -> None:
    assert wilson_interval(successes, n) == pytest.approx((low, high), abs=2e-6)


def _digests(run_dir: Path) -> dict[str, str]:
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest()
        for p in run_dir.iterdir()
        if p.is_file() and p.name != ".lock"
    }


def _episodes_by_hand(run_dir: Path, episodes: int, seed: int) -> list[dict]:
    """Greedy episodes of the run's last checkpoint, played without etgl's evaluation code."""
    config = etgl.load(run_dir).config
    comps = build_components(config)
    restore_checkpoint(comps, load_checkpoint(run_dir).state)
    policy, env = comps.algo.policy(), comps.env
    out = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed if i == 0 else None)
        total, steps, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            total, steps, done = total + float(reward), steps + 1, terminated or truncated
        final = obs["achieved_goal"]
        out.append(
            {
                "success": int(info["is_success"]),
                "length": steps,
                "return": total,
                "final": (float(final[0]), float(final[1])),
            }
        )
    return out


def test_evaluate_a_run_while_its_writer_holds_it(trained: Path, tmp_path: Path) -> None:
    before = _digests(trained)
    lock = RunLock(trained).acquire()  # a live writer: evaluate reads, never locks or writes
    try:
        result = runner.invoke(
            app, ["evaluate", str(trained), "--episodes", "6", "--out", str(tmp_path / "ev")]
        )
    finally:
        lock.release()
    assert result.exit_code == 0, result.output
    assert _digests(trained) == before
    (folder,) = [p for p in (tmp_path / "ev").iterdir() if p.is_dir()]
    assert folder.is_dir() and folder.name.endswith("-online-n6-s0")
    summary = json.loads((folder / "summary.json").read_text())
    with open(folder / "episodes.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    # The same 6 episodes played here by hand: the checkpoint's actor on a fresh env reset
    # with seed 0, then unseeded, each to its end (Wall-maze ends at success or 100 steps).
    by_hand = _episodes_by_hand(trained, 6, seed=0)
    assert [(int(r["success"]), int(r["length"])) for r in rows] == [
        (e["success"], e["length"]) for e in by_hand
    ]
    for row, episode in zip(rows, by_hand, strict=True):
        assert float(row["return"]) == pytest.approx(episode["return"], abs=1e-9)
        assert (float(row["final_x"]), float(row["final_y"])) == episode["final"]
    successes = sum(e["success"] for e in by_hand)
    assert summary["episodes"] == 6 and summary["success_rate"] == successes / 6
    assert summary["mean_return"] == pytest.approx(sum(e["return"] for e in by_hand) / 6)
    assert summary["mean_length"] == sum(e["length"] for e in by_hand) / 6
    assert (summary["success_low_95"], summary["success_high_95"]) == pytest.approx(
        wilson_interval(successes, 6)
    )
    assert (
        summary["checkpoint_frames"] == json.loads((trained / "summary.json").read_text())["frames"]
    )
    assert (folder / "ends.png").read_bytes()[:4] == b"\x89PNG"  # Wall-maze draws its layout
    table = (tmp_path / "ev" / "evaluation.csv").read_text()
    assert table.startswith("run_dir,checkpoint,checkpoint_frames,actor,seed,episodes")


def test_the_python_api_acts_as_the_checkpoint_and_takes_batches(trained: Path) -> None:
    agent = etgl.load(trained)
    assert agent.actor == "online" and agent.config.seed == 3
    comps = build_components(agent.config)
    restore_checkpoint(comps, load_checkpoint(trained).state)
    env = agent.make_env()
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(agent.act(obs), comps.algo.policy()(obs))
    batch = {key: np.stack([value, value * 0.5]) for key, value in obs.items()}
    actions = agent.act(batch)
    assert actions.shape == (2, 2)
    np.testing.assert_array_equal(actions[0], agent.act(obs))
    target = etgl.load(trained, actor="target")
    np.testing.assert_array_equal(target.act(obs), comps.algo.target_policy()(obs))


def test_bad_evaluate_input_exits_2_with_one_paragraph(trained: Path, tmp_path: Path) -> None:
    bad_actor = runner.invoke(app, ["evaluate", str(trained), "--actor", "middle"])
    assert bad_actor.exit_code == 2 and "not an actor" in bad_actor.output
    empty = tmp_path / "empty-run"
    empty.mkdir()
    (empty / "config.toml").write_text((trained / "config.toml").read_text())
    missing = runner.invoke(app, ["evaluate", str(empty)])
    assert missing.exit_code == 2 and "no checkpoint to evaluate" in " ".join(
        missing.output.split()
    )
    assert "Traceback" not in missing.output


def test_the_python_api_example_in_the_docs_runs(tmp_path: Path) -> None:
    text = (Path(__file__).resolve().parents[1] / "docs" / "python-api.md").read_text()
    code = text.split("```python\n", 1)[1].split("```", 1)[0]
    printed: list[str] = []
    exec(code, {"RUN": tmp_path / "run", "print": printed.append})
    assert printed[0].startswith("trained 6") and "final eval success" in printed[0]
    assert printed[1].endswith("of 5 greedy episodes reached the goal")
    assert (tmp_path / "run" / "summary.json").is_file()


def test_a_run_keeps_its_best_agent_and_evaluate_reads_it(trained: Path, tmp_path: Path) -> None:
    import torch

    with open(trained / "metrics.csv", newline="") as handle:
        evals = [(int(r["frames"]), float(r["eval_success"])) for r in csv.DictReader(handle)]
    best = max(success for _, success in evals)
    best_frames = max(frames for frames, success in evals if success == best)  # ties: the later
    status = json.loads((trained / "run.json").read_text())
    assert (status["best_frames"], status["best_success"]) == (best_frames, best)
    saved = torch.load(trained / "best.pt", weights_only=False)
    assert (saved["frames"], saved["success"]) == (best_frames, best)
    agent = etgl.load(trained, checkpoint="best")
    assert (agent.checkpoint, agent.checkpoint_frames) == ("best.pt", best_frames)
    weights = saved["algo"]["actor"]["net.0.weight"].numpy()
    np.testing.assert_array_equal(agent.policy.weights[0], weights.T)
    result = runner.invoke(
        app,
        [
            "evaluate",
            str(trained),
            "--checkpoint",
            "best",
            "--episodes",
            "2",
            "--out",
            str(tmp_path),
        ],
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / f"best-f{best_frames}-online-n2-s0" / "summary.json").is_file()
    bad = runner.invoke(app, ["evaluate", str(trained), "--checkpoint", "first"])
    assert bad.exit_code == 2 and "use last or best" in bad.output


def test_evaluate_draws_a_video_of_the_first_episodes(trained: Path, tmp_path: Path) -> None:
    from PIL import Image

    video = tmp_path / "agent.gif"
    args = ["evaluate", str(trained), "--episodes", "2", "--out", str(tmp_path / "ev")]
    result = runner.invoke(app, [*args, "--video", str(video), "--video-episodes", "2"])
    assert result.exit_code == 0, result.output
    assert f"video: {video}" in _words(result.output)  # the file, not only its folder
    with Image.open(video) as gif:
        frames = gif.n_frames
    # The same two episodes as the evaluation's (same seed): a frame per state, the last one
    # again (GIF merges repeated frames, so at most that many).
    with open(next((tmp_path / "ev").glob("*/episodes.csv")), newline="") as handle:
        lengths = [int(r["length"]) for r in csv.DictReader(handle)]
    assert 10 < frames <= sum(lengths) + 3
    bad = runner.invoke(app, [*args, "--video", str(tmp_path / "agent.avi")])
    assert bad.exit_code == 2 and ".gif and .mp4 videos" in bad.output
    # Wall-maze has no renderer of its own: the env view is refused, naming the one it has.
    env_view = runner.invoke(app, [*args, "--video", str(video), "--video-view", "env"])
    assert env_view.exit_code == 2 and "--video-view layout draws its layout" in env_view.output


@pytest.fixture(scope="module")
def trained_umaze(tmp_path_factory) -> Path:
    """A MuJoCo env's run, its episodes cut to 30 steps so a video of one is quick."""
    run_dir = tmp_path_factory.mktemp("evaluate-umaze") / "run"
    sets = [*TINY, "env.max_steps=30", "schedule.eval_every=600"]
    config = etgl.make_config(env="umaze", preset="ddpg", frames=600, seed=0, sets=sets)
    etgl.train(config, run_dir)
    return run_dir


def test_a_mujoco_env_is_rendered_by_mujoco_into_an_mp4(trained_umaze: Path, tmp_path: Path):
    if why := offscreen_gl_missing():
        pytest.skip(f"MuJoCo cannot render offscreen here: {why}")
    import imageio.v2 as imageio

    path = tmp_path / "agent.mp4"
    args = ["evaluate", str(trained_umaze), "--episodes", "1", "--out", str(tmp_path / "ev")]
    result = runner.invoke(app, [*args, "--video", str(path)])  # auto: MuJoCo's renderer
    assert result.exit_code == 0, result.output
    frames = [frame for frame in imageio.get_reader(path)]  # not list(): its len() is inf
    assert len(frames) == 31  # the reset and each of the 30 steps
    assert frames[0].shape == (480, 480, 3)
    steps = itertools.pairwise(frames)
    moved = [np.abs(b.astype(int) - a.astype(int)).mean() for a, b in steps]
    assert max(moved) > 0.05  # the robot moves across the frames
    # The same episode drawn over the layout (matplotlib) is another video, not this one.
    drawn = tmp_path / "drawn.mp4"
    result = runner.invoke(app, [*args, "--video", str(drawn), "--video-view", "layout"])
    assert result.exit_code == 0, result.output
    assert imageio.get_reader(drawn).get_meta_data()["size"] != (480, 480)


def test_no_offscreen_gl_is_one_paragraph_naming_what_to_install(
    trained_umaze: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(video, "gl_backend", lambda: None)
    args = ["evaluate", str(trained_umaze), "--episodes", "1", "--out", str(tmp_path / "ev")]
    result = runner.invoke(app, [*args, "--video", str(tmp_path / "a.gif"), "--video-view", "env"])
    assert result.exit_code == 2
    text = " ".join(result.output.split())
    for words in ("cannot render offscreen", "libegl1", "libosmesa6", "--video-view layout"):
        assert words in text, words
    assert not (tmp_path / "a.gif").exists()


@pytest.mark.parametrize("fmt", ["torch-export", "onnx"])
@pytest.mark.parametrize("preset", ["ddpg", "sac"])
def test_the_exported_actor_acts_as_the_checkpoint(
    trained: Path, tmp_path: Path, preset: str, fmt: str
) -> None:
    import torch

    run_dir = trained
    if preset == "sac":
        sets = [s for s in TINY if "updates_per_episode" not in s] + ["schedule.update_every=50"]
        config = etgl.make_config(env="wallmaze", preset="sac", frames=600, seed=1, sets=sets)
        run_dir = tmp_path / "sac"
        etgl.train(config, run_dir)
    path = tmp_path / ("actor.onnx" if fmt == "onnx" else "actor.pt2")
    result = runner.invoke(app, ["export", str(run_dir), "--out", str(path), "--format", fmt])
    assert result.exit_code == 0, result.output
    agent = etgl.load(run_dir)
    env = agent.make_env()
    rows = []
    for seed in range(5):  # five different observations, as one batch
        obs, _ = env.reset(seed=seed)
        rows.append(obs)
    batch = {key: np.stack([o[key] for o in rows]) for key in ("observation", "desired_goal")}
    if fmt == "onnx":  # run by onnxruntime, without torch
        import onnxruntime

        session = onnxruntime.InferenceSession(str(path))
        (actions,) = session.run(None, batch)
    else:
        exported = torch.export.load(str(path)).module()
        with torch.no_grad():
            actions = exported(
                torch.from_numpy(batch["observation"]), torch.from_numpy(batch["desired_goal"])
            ).numpy()
    np.testing.assert_allclose(actions, agent.act(batch), rtol=1e-5, atol=1e-6)
    bad = runner.invoke(app, ["export", str(run_dir), "--format", "torchscript"])
    assert bad.exit_code == 2 and "not an export format" in bad.output


def test_a_folder_of_runs_is_evaluated_run_by_run_into_one_table(trained: Path, tmp_path):
    root = tmp_path / "runs"
    root.mkdir()
    for seed in (0, 1):
        etgl.train(
            etgl.make_config(env="wallmaze", preset="ddpg", frames=600, seed=seed, sets=TINY),
            root / f"s{seed}",
        )
    args = ["evaluate", str(root), "--episodes", "3", "--seed", "5"]
    asked = runner.invoke(app, args)  # a folder of runs is not one run: asked for by --all
    assert asked.exit_code == 2
    said = _words(asked.output)
    assert "each of the 2 runs found, 3 episodes each (6 in all)" in said and "--all" in said
    assert not (root / "evaluation.csv").exists() and not (root / "s0" / "evaluations").exists()
    result = runner.invoke(app, [*args, "--all"])
    assert result.exit_code == 0, result.output
    assert "evaluating 2 runs x 3 episodes (6 episodes)" in result.output
    with open(root / "evaluation.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [Path(r["run_dir"]).name for r in rows] == ["s0", "s1"]
    assert all(r["episodes"] == "3" and r["seed"] == "5" for r in rows)
    for seed in (0, 1):  # and each run keeps its own evaluation folder
        (folder,) = (root / f"s{seed}" / "evaluations").iterdir()
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["success_rate"] == float(rows[seed]["success_rate"])


def test_video_every_records_greedy_episodes_and_changes_no_number(tmp_path: Path) -> None:
    from PIL import Image

    sets = [*TINY, "schedule.eval_every=300"]
    plain = etgl.make_config(env="wallmaze", preset="ddpg", frames=1200, seed=3, sets=sets)
    etgl.train(plain, tmp_path / "plain")
    args = ["train", "--env", "wallmaze", "--preset", "ddpg", "--frames", "1200", "--seed", "3"]
    args += [arg for s in sets for arg in ("--set", s)]
    result = runner.invoke(
        app, [*args, "--video-every", "600", "--quiet", "--out", str(tmp_path / "v")]
    )
    assert result.exit_code == 0, result.output
    # At the first evaluation at or after 600 and 1,200 frames (episodes of 100 frames end
    # on multiples of 100 here), one episode each, drawn over the layout (Wall-maze's view).
    assert sorted(p.name for p in (tmp_path / "v" / "videos").iterdir()) == [
        "f1200.gif",
        "f600.gif",
    ]
    with Image.open(tmp_path / "v" / "videos" / "f600.gif") as gif:
        assert gif.n_frames > 10
    for name in ("episodes.csv", "metrics.csv"):
        with open(tmp_path / "plain" / name) as a, open(tmp_path / "v" / name) as b:
            drop = ("fps", "wall_s")
            rows_a = [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(a)]
            rows_b = [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(b)]
        assert rows_a == rows_b, name


def test_auto_view_draws_the_layout_where_mujoco_cannot_render(
    trained_umaze: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from PIL import Image

    def cannot(*args, **kwargs):
        raise video.no_gl_error("MUJOCO_GL=egl: no EGL display")

    monkeypatch.setattr(video, "gl_backend", lambda: "egl")  # a library found, yet no driver
    monkeypatch.setattr(video, "_render_in_child", cannot)
    args = ["evaluate", str(trained_umaze), "--episodes", "1", "--out", str(tmp_path / "ev")]
    result = runner.invoke(app, [*args, "--video", str(tmp_path / "a.gif")])
    assert result.exit_code == 0, result.output
    assert "Drawing its layout instead" in " ".join(result.output.split())
    with Image.open(tmp_path / "a.gif") as gif:
        assert gif.n_frames > 5 and gif.size != (480, 480)  # matplotlib's, not MuJoCo's
    explicit = runner.invoke(
        app, [*args, "--video", str(tmp_path / "b.gif"), "--video-view", "env"]
    )
    assert explicit.exit_code == 2 and "cannot render offscreen" in explicit.output


def test_evaluate_bounds_its_counts(trained: Path, tmp_path: Path) -> None:
    for flag, value in (("--episodes", "1000000000000"), ("--video-episodes", "1000")):
        result = runner.invoke(app, ["evaluate", str(trained), flag, value, "--out", str(tmp_path)])
        assert result.exit_code == 2, result.output
        assert f"{flag} {value}: it takes a whole number from 1 to" in result.output
    assert not list(tmp_path.iterdir())


def test_an_interrupted_evaluate_keeps_the_episodes_that_finished(
    trained: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import os
    import signal

    from etgl_cli.experiments import agent_evaluation

    episodes, calls = agent_evaluation.greedy_episodes, [0]

    def ctrl_c_after_the_fifth(*args, **kwargs):  # Ctrl-C as the 5th episode ends
        calls[0] += 1
        done = episodes(*args, **kwargs)
        if calls[0] == 5:
            os.kill(os.getpid(), signal.SIGINT)
        return done

    monkeypatch.setattr(agent_evaluation, "greedy_episodes", ctrl_c_after_the_fifth)
    result = runner.invoke(
        app, ["evaluate", str(trained), "--episodes", "100000", "--out", str(tmp_path / "cut")]
    )
    assert result.exit_code == 130, result.output
    said = " ".join(result.output.split())
    assert "interrupted (SIGINT)" in said and "holds 5 of 100,000 episodes" in said
    (folder,) = [p for p in (tmp_path / "cut").iterdir() if p.is_dir()]
    assert folder.name.endswith("-online-n5-s0")
    summary = json.loads((folder / "summary.json").read_text())
    assert (summary["episodes"], summary["episodes_requested"], summary["interrupted"]) == (
        5,
        100_000,
        "SIGINT",
    )
    monkeypatch.setattr(agent_evaluation, "greedy_episodes", episodes)
    whole = runner.invoke(
        app, ["evaluate", str(trained), "--episodes", "5", "--out", str(tmp_path / "whole")]
    )
    assert whole.exit_code == 0, whole.output
    (full,) = [p for p in (tmp_path / "whole").iterdir() if p.is_dir()]
    assert (folder / "episodes.csv").read_text() == (full / "episodes.csv").read_text()
    assert json.loads((full / "summary.json").read_text())["interrupted"] is None


def test_sigterm_ends_a_long_evaluate_within_seconds(trained: Path, tmp_path: Path) -> None:
    import select
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "ev"
    cmd = [sys.executable, "-m", "etgl_cli.cli", "evaluate", str(trained), "--out", str(out)]
    proc = subprocess.Popen(
        [*cmd, "--episodes", "1000000"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert proc.stderr is not None
        deadline, line = time.monotonic() + 120, ""
        while "evaluating 1 run x" not in line and time.monotonic() < deadline:
            ready, _, _ = select.select([proc.stderr], [], [], 5)
            line = proc.stderr.readline() if ready else ""
        assert "evaluating 1 run x 1,000,000 episodes" in line  # it is under way
        time.sleep(5)  # loaded, and some episodes in
        proc.send_signal(signal.SIGTERM)
        try:
            _, err = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            pytest.fail("SIGTERM did not stop etgl evaluate within 20 s")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 143, err
    assert "interrupted (SIGTERM)" in err and "of 1,000,000 episodes" in err
    (folder,) = [p for p in out.iterdir() if p.is_dir()]
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["interrupted"] == "SIGTERM" and 0 < summary["episodes"] < 1_000_000


def test_evaluate_says_when_it_passes_over_a_damaged_checkpoint(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    sets = [*TINY, "schedule.checkpoint_every=300"]  # checkpoints at ~300 and the end, ~500
    etgl.train(
        etgl.make_config(env="wallmaze", preset="ddpg", frames=500, seed=3, sets=sets), run_dir
    )
    previous = load_checkpoint(run_dir).state["loop"]["frames"]
    checkpoint = run_dir / "checkpoint.pt"
    checkpoint.write_bytes(checkpoint.read_bytes()[:1000])  # cut short
    result = runner.invoke(
        app, ["evaluate", str(run_dir), "--episodes", "2", "--out", str(tmp_path / "ev")]
    )
    assert result.exit_code == 0, result.output
    said = " ".join(result.output.split())
    assert f"warning: '{run_dir}': checkpoint.pt" in said and "checksum" in said
    assert "evaluating the previous checkpoint (checkpoint.prev.pt" in said
    (folder,) = [p for p in (tmp_path / "ev").iterdir() if p.is_dir()]
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["checkpoint"] == "checkpoint.prev.pt"
    assert summary["checkpoint_frames"] < previous


# --------------------------------------------------------------------------- hard to break


def _words(output: str) -> str:
    return " ".join(output.split())


@pytest.mark.parametrize(
    ("edit", "said"),
    [
        (("    128,\n", "    64,\n"), "algo.hidden (was [128, 128, 128], now [64, 64, 64])"),
        (("max_steps = 100", "max_steps = 50"), "env.max_steps (was 100, now 50)"),
    ],
    ids=["shapes", "no-shapes"],
)
def test_a_config_edited_after_its_checkpoint_is_refused_everywhere(
    trained: Path, tmp_path: Path, edit: tuple[str, str], said: str
) -> None:
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    text = (run / "config.toml").read_text()
    assert edit[0] in text
    (run / "config.toml").write_text(text.replace(*edit))
    for args in (
        ["evaluate", str(run), "--episodes", "1"],
        ["evaluate", str(run), "--episodes", "1", "--checkpoint", "best"],
        ["export", str(run), "--out", str(tmp_path / "actor.pt2")],
    ):
        result = runner.invoke(app, args)
        assert result.exit_code == 2, (args, result.output)
        assert said in _words(result.output) and "was changed since" in result.output, args
    with pytest.raises(UserError, match=r"was changed since checkpoint\.pt was written"):
        etgl.load(run)
    assert not (run / "evaluations").exists() and not (tmp_path / "actor.pt2").exists()


def test_a_checkpoint_that_records_no_config_still_refuses_networks_that_do_not_fit(
    trained: Path, tmp_path: Path
) -> None:
    import torch

    run = tmp_path / "run"
    shutil.copytree(trained, run)
    best = torch.load(run / "best.pt", weights_only=False)
    best.pop("config", None)  # as best.pt was written before it recorded its config
    torch.save(best, run / "best.pt")
    text = (run / "config.toml").read_text()
    (run / "config.toml").write_text(text.replace("    128,\n", "    64,\n"))
    with pytest.raises(UserError, match=r"do not fit the run's config\.toml"):
        etgl.load(run, checkpoint="best")


def _proc_missing() -> bool:
    return not Path("/proc/self").is_dir()


@pytest.mark.skipif(_proc_missing(), reason="needs Linux's /proc (a folder that takes no files)")
@pytest.mark.parametrize(
    ("args", "said"),
    [
        (["evaluate", "--video", "/proc/v.gif"], "--video '/proc/v.gif' cannot be written"),
        (["evaluate", "--video", "/proc/v.mp4"], "--video '/proc/v.mp4' cannot be written"),
        (["evaluate", "--video", "{tmp}/taken.gif"], "taken.gif' is a folder; give a file name"),
        (["evaluate", "--out", "/proc/ev"], "--out '/proc/ev' cannot be written"),
        (["export", "--out", "/proc/actor.pt2"], "--out '/proc/actor.pt2' cannot be written"),
        (["export", "--out", "{tmp}"], "is a folder; give a file name, such as"),
        (["export", "--format", "onnx", "--out", "{tmp}/x.pt2"], "ends in .pt2, the suffix"),
    ],
)
def test_an_output_path_that_cannot_be_written_is_refused_before_the_work(
    trained: Path, tmp_path: Path, args: list[str], said: str
) -> None:
    if args[-1].endswith(".mp4") and video.mp4_writer_missing():
        pytest.skip("MP4 needs imageio-ffmpeg (the video extra)")
    (tmp_path / "taken.gif").mkdir()  # a folder where a file is asked for
    words = [arg.replace("{tmp}", str(tmp_path)) for arg in args]
    command, options = words[0], words[1:]
    if command == "evaluate":
        options += ["--episodes", "1"]
        if "--out" not in options:
            options += ["--out", str(tmp_path / "ev")]
    before = _digests(trained)
    result = runner.invoke(app, [command, str(trained), *options])
    assert result.exit_code == 2, result.output
    assert said in _words(result.output)
    assert list(tmp_path.iterdir()) == [tmp_path / "taken.gif"] and _digests(trained) == before
    assert not (trained / "evaluations").exists()


def test_export_names_its_format_by_the_suffix_and_keeps_torch_noise_off_the_terminal(
    trained: Path, tmp_path: Path
) -> None:
    import subprocess
    import sys

    import onnxruntime

    path = tmp_path / "actor.onnx"  # no --format: the suffix says ONNX
    done = subprocess.run(
        [sys.executable, "-m", "etgl_cli", "export", str(trained), "--out", str(path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"{path}: the online actor") and "onnxruntime" in done.stdout
    assert done.stderr == ""  # e.g. torch's "torchvision is not installed" log lines
    session = onnxruntime.InferenceSession(str(path))
    assert [i.name for i in session.get_inputs()] == ["observation", "desired_goal"]


def test_act_refuses_what_is_not_an_observation_naming_the_shapes(trained: Path) -> None:
    import warnings

    agent = etgl.load(trained)
    obs, _ = agent.make_env().reset(seed=0)
    o, g = obs["observation"], obs["desired_goal"]
    bad = {
        "no goal": {"observation": o},
        "flat array": np.concatenate([o, g]),
        "wrong length": {"observation": np.zeros(5), "desired_goal": g},
        "4 observations, 3 goals": {
            "observation": np.stack([o] * 4),
            "desired_goal": np.stack([g] * 3),
        },
        "empty batch": {"observation": np.zeros((0, 2)), "desired_goal": np.zeros((0, 2))},
        "None": None,
        "not numbers": {"observation": ["a", "b"], "desired_goal": g},
        "NaN": {"observation": o * np.nan, "desired_goal": g},
        "inf": {"observation": o, "desired_goal": g + np.inf},
    }
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy warning on the way either
        for case, given in bad.items():
            with pytest.raises(etgl.ObservationError) as caught:
                agent.act(given)
            assert isinstance(caught.value, ValueError) and isinstance(caught.value, UserError)
            message = str(caught.value)
            named = "NaN or inf" if case in ("NaN", "inf") else "[B, 2] and [B, 2]"
            assert named in message, (case, message)
    assert agent.act({"observation": list(o), "desired_goal": tuple(g)}).shape == (2,)


def test_a_path_that_is_not_a_run_is_said_for_what_it_is(trained: Path, tmp_path: Path) -> None:
    with pytest.raises(UserError, match="'/no/such/path' does not exist"):
        etgl.load("/no/such/path")
    with pytest.raises(UserError, match="is a file, not a run folder") as caught:
        etgl.load(trained / "config.toml")
    assert f"'{trained}', the run folder this file is in" in str(caught.value)
    sweep = tmp_path / "sweep"
    (sweep / "trials").mkdir(parents=True)
    (sweep / "sweep.json").write_text("{}")
    shutil.copytree(trained, sweep / "trials" / "ddpg-s3")
    result = runner.invoke(app, ["export", str(sweep)])
    assert result.exit_code == 2
    text = _words(result.output)
    assert "is a sweep folder (sweep.json), not a run" in text
    assert f"etgl export {sweep / 'trials' / 'ddpg-s3'}" in text
    with pytest.raises(UserError, match=r"etgl_cli\.load\("):
        etgl.load(sweep)
    empty = tmp_path / "no-checkpoint"
    empty.mkdir()
    (empty / "config.toml").write_text((trained / "config.toml").read_text())
    result = runner.invoke(app, ["export", str(empty)])
    assert result.exit_code == 2
    assert "no checkpoint to export" in _words(result.output)
    assert "export it after that" in _words(result.output)


def test_make_config_takes_str_and_path_and_names_a_bad_argument(tmp_path: Path) -> None:
    file = tmp_path / "mine.toml"
    file.write_text('[env]\nname = "wallmaze"\n[schedule]\nwarmup = 200\n')
    for given in (str(file), file):
        assert etgl.make_config(config_file=given).schedule.warmup == 200
    one = etgl.make_config(env="wallmaze", sets="schedule.warmup=300")  # one setting
    assert one.schedule.warmup == 300
    with pytest.raises(etgl.ArgumentError, match=r"no argument 'frame'\. Did you mean 'frames'"):
        etgl.make_config(frame=5000)
    with pytest.raises(TypeError, match="sets takes a list"):
        etgl.make_config(sets=[5])
    with pytest.raises(TypeError, match="config_file takes a path"):
        etgl.make_config(config_file=5)
    signature = '`etgl.load(run_dir, actor=None, checkpoint="last")`'
    assert signature in (Path(__file__).resolve().parents[1] / "docs" / "python-api.md").read_text()


def test_the_video_caption_finishes_its_sentence() -> None:
    tracks = [{"positions": [0, 1, 2], "success": False}, {"positions": [0, 1], "success": True}]
    assert video._caption(0, 2, tracks) == "episode 1, step 2 did not reach the goal"
    assert video._caption(1, 1, tracks) == "episode 2, step 1 reached the goal"
    assert video._caption(0, 1, tracks) == "episode 1, step 1"


def test_one_episode_of_one_run_is_said_in_the_singular(trained: Path, tmp_path: Path) -> None:
    args = ["evaluate", str(trained), "--episodes", "1", "--out", str(tmp_path / "ev")]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    said = _words(result.output)
    assert "evaluating 1 run x 1 episode, seed 0" in said
    assert "etgl evaluate: 1 episode per run, seed 0" in said
    assert "1 episodes" not in said and "1 runs" not in said


def test_a_run_without_a_checkpoint_is_refused_before_anything_is_printed(
    trained: Path, tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    shutil.copytree(trained, run_dir)
    for path in run_dir.glob("checkpoint*.pt"):
        path.unlink()
    result = runner.invoke(app, ["evaluate", str(run_dir), "--episodes", "3"])
    assert result.exit_code == 2, result.output
    assert result.output.startswith("error: The run in"), result.output
    assert "has no checkpoint to evaluate" in _words(result.output)
    assert "evaluating" not in result.output and not (run_dir / "evaluations").exists()
