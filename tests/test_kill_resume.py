"""A training run killed with SIGKILL resumes from its last checkpoint and ends as an uninterrupted
run does; a second writer on the same output folder is refused."""
from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from agents.io import output_lock
from plmr_cli.main import main

CONFIG = """
env_id = "Pendulum-v1"
policy = "global"
steps = 1000
seed = 3
eval_every = 0
eval_episodes = 0
checkpoint_every = 150
[ddpg]
learning_starts = 200
batch_size = 32
"""


def _plmr(*args: str) -> list[str]:
    return [sys.executable, "-c", "from plmr_cli.main import entry; entry()", *args]


def _rows(folder: Path) -> list[dict]:
    with open(folder / "episodes.csv") as fh:
        return [{k: v for k, v in r.items() if "wall" not in k} for r in csv.DictReader(fh)]


def test_sigkill_then_resume_matches_uninterrupted(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    full, killed = tmp_path / "full", tmp_path / "killed"
    subprocess.run(_plmr("train", "--config", str(cfg), "--out", str(full), "-q"), check=True, env=env, timeout=600)

    proc = subprocess.Popen(_plmr("train", "--config", str(cfg), "--out", str(killed), "-q"), env=env)
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        resume = killed / "resume.pt"
        if resume.exists() and (killed / "episodes.csv").exists() and len(_rows(killed)) >= 3:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL

    subprocess.run(_plmr("train", "--config", str(cfg), "--out", str(killed), "--resume", "-q"), check=True,
                   env=env, timeout=600)
    assert _rows(killed) == _rows(full)


def test_second_writer_on_the_same_folder_is_refused(tmp_path, capsys):
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG.replace("steps = 1000", "steps = 50"))
    out = tmp_path / "busy"
    with output_lock(out):
        assert main(["train", "--config", str(cfg), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "in use" in err
    assert not (out / "episodes.csv").exists()
