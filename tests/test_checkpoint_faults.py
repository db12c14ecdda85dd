"""Damaged checkpoints, a full disk and an edited config on --resume: a correct resume from the
previous checkpoint, or exit 2 with one paragraph; never a traceback, never a lost run."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
from test_durable import RUN, assert_same_run, count_rows, etgl, run_until

from etgl_cli.errors import UserError
from etgl_cli.runfolder.checkpoints import CHECKPOINT, LEDGER, PREVIOUS, load_checkpoint


@pytest.fixture(scope="module")
def straight(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("straight") / "run"
    done = subprocess.run(etgl("train", *RUN, "--quiet", "--out", str(out)), capture_output=True)
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def killed(tmp_path_factory) -> Path:
    """A run SIGKILLed after a few checkpoints (both checkpoint files present)."""
    run_dir = tmp_path_factory.mktemp("killed") / "run"
    cmd = etgl("train", *RUN, "--quiet", "--out", str(run_dir))
    assert run_until(cmd, run_dir, 40, signal.SIGKILL) == -signal.SIGKILL
    assert (run_dir / CHECKPOINT).is_file() and (run_dir / PREVIOUS).is_file()
    return run_dir


def damage(path: Path, how: str, rng: np.random.Generator) -> None:
    data = bytearray(path.read_bytes())
    if how == "truncate":
        path.write_bytes(bytes(data[: len(data) // 2]))
    elif how == "zero":
        path.write_bytes(b"")
    elif how == "random":
        path.write_bytes(rng.bytes(len(data)))
    else:  # flip one byte at offset `how`
        offset = int(how) % len(data)
        data[offset] ^= 0xFF
        path.write_bytes(bytes(data))


def resume(run_dir: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        etgl("train", "--resume", str(run_dir), "--quiet"),
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_a_damaged_latest_checkpoint_resumes_from_the_previous_one(straight, killed, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(killed, run_dir)
    damage(run_dir / CHECKPOINT, "truncate", np.random.default_rng(0))
    done = resume(run_dir)
    assert done.returncode == 0, done.stderr
    said = " ".join(done.stderr.split())
    assert "warning: checkpoint.pt" in said and "continuing from the previous checkpoint" in said
    assert "Traceback" not in said
    assert json.loads((run_dir / "run.json").read_text())["resumed_from"] == PREVIOUS
    assert_same_run(straight, run_dir)  # the previous checkpoint's continuation is exact


def test_byte_flips_anywhere_zeroed_or_random_files_pass_to_the_previous_one(killed, tmp_path):
    size = (killed / CHECKPOINT).stat().st_size
    damages = [str(offset) for offset in np.linspace(0, size - 1, 7).astype(int)]
    for how in [*damages, "zero", "random"]:
        run_dir = tmp_path / f"damaged-{how}"
        shutil.copytree(killed, run_dir)
        damage(run_dir / CHECKPOINT, how, np.random.default_rng(0))
        loaded = load_checkpoint(run_dir)
        assert loaded.name == PREVIOUS, how
        said = "empty (0 bytes)" if how == "zero" else "checksum"
        assert said in loaded.passed_over[0], (how, loaded.passed_over)


@pytest.mark.parametrize("how", ["truncate", "zero", "random"])
def test_no_checkpoint_that_verifies_is_exit_2_with_one_paragraph(killed, tmp_path, how):
    run_dir = tmp_path / "run"
    shutil.copytree(killed, run_dir)
    rng = np.random.default_rng(1)
    damage(run_dir / CHECKPOINT, how, rng)
    damage(run_dir / PREVIOUS, how, rng)
    rows_before = count_rows(run_dir / "episodes.csv")
    done = resume(run_dir)
    assert done.returncode == 2, done.stderr
    message = " ".join(done.stderr.split())
    assert message.startswith("error:") and "Traceback" not in message
    assert CHECKPOINT in message and PREVIOUS in message and "start the run again" in message
    assert count_rows(run_dir / "episodes.csv") == rows_before  # nothing was touched


def test_a_run_from_before_checksums_with_an_empty_checkpoint_says_so(killed, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(killed, run_dir)
    (run_dir / LEDGER).unlink()
    (run_dir / PREVIOUS).unlink()
    (run_dir / CHECKPOINT).write_bytes(b"")
    with pytest.raises(UserError, match=r"checkpoint.pt is empty \(0 bytes\)"):
        load_checkpoint(run_dir)
    done = resume(run_dir)
    assert done.returncode == 2 and "checkpoint.pt is empty (0 bytes)" in " ".join(
        done.stderr.split()
    )


@pytest.mark.parametrize(
    ("edit", "named"),
    [
        (("hidden = [", "hidden = [\n    64,"), "algo.hidden"),
        (("batch_size = 128", "batch_size = 64"), "schedule.batch_size (was 128, now 64)"),
    ],
    ids=["algo.hidden", "schedule.batch_size"],
)
def test_resume_refuses_an_edited_config_naming_the_keys(killed, tmp_path, edit, named):
    run_dir = tmp_path / "run"
    shutil.copytree(killed, run_dir)
    config = run_dir / "config.toml"
    text = config.read_text()
    assert edit[0] in text
    config.write_text(text.replace(edit[0], edit[1], 1))
    done = resume(run_dir)
    assert done.returncode == 2, done.stderr
    said = " ".join(done.stderr.split())
    assert (
        named in said and "only --frames and --track may change" in said and "Traceback" not in said
    )


def _mount_tmpfs(path: Path, size: str) -> None:
    path.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({mounted.stderr.decode().strip()[:200]})")


def test_a_full_disk_during_a_checkpoint_keeps_a_checkpoint_to_resume_from(straight, tmp_path):
    disk = tmp_path / "disk"
    _mount_tmpfs(disk, "3m")  # a few checkpoints of this run fit, not all of them
    try:
        run_dir = disk / "run"
        done = subprocess.run(
            etgl("train", *RUN, "--quiet", "--out", str(run_dir)), capture_output=True, text=True
        )
        assert done.returncode == 1, done.stderr
        said = " ".join(done.stderr.split())
        assert "No space left on device" in said and "Traceback" not in said
        status = json.loads((run_dir / "run.json").read_text())
        assert status["status"] == "failed" and "No space left on device" in status["error"]
        assert not list(run_dir.glob("*.tmp"))
        kept = tmp_path / "kept"
        shutil.copytree(run_dir, kept)
    finally:
        subprocess.run(["umount", str(disk)], check=False)
    load_checkpoint(kept)  # one verifies
    again = resume(kept)  # on a disk with room: the run goes on to the straight run's end
    assert again.returncode == 0, again.stderr
    assert_same_run(straight, kept)


def test_a_junk_ledger_is_not_trusted_the_checkpoints_are_verified_and_it_is_rebuilt(
    killed, tmp_path, capsys
):
    import hashlib

    run_dir = tmp_path / "run"
    shutil.copytree(killed, run_dir)
    (run_dir / LEDGER).write_text("not json {")
    for_evaluate = load_checkpoint(run_dir, purpose="evaluate")  # reads, writes nothing
    assert for_evaluate.name == CHECKPOINT and not for_evaluate.passed_over
    assert (run_dir / LEDGER).read_text() == "not json {"
    loaded = load_checkpoint(run_dir)  # a resume: the ledger is written anew
    assert loaded.name == CHECKPOINT and not loaded.passed_over
    warning = " ".join(capsys.readouterr().err.split())
    assert "warning: checkpoints.json" in warning and "is damaged" in warning
    assert "verified by loading it instead, and the ledger is written anew" in warning
    digests = json.loads((run_dir / LEDGER).read_text())["sha256"]
    for name in (PREVIOUS, CHECKPOINT):
        assert hashlib.sha256((run_dir / name).read_bytes()).hexdigest() in digests
    # The rebuilt ledger guards again: a changed latest checkpoint passes to the previous one.
    damage(run_dir / CHECKPOINT, "4096", np.random.default_rng(0))
    assert load_checkpoint(run_dir).name == PREVIOUS
