"""Issue 19, interrupts and progress: SIGINT / SIGTERM during ``plmr train`` save a resumable checkpoint
(or say there is nothing to save yet), print one line and exit 130 / 143; ``--resume`` then ends as an
uninterrupted run does. Off a terminal, ``plmr train`` prints a progress line every ~30 s.

The in-process tests send the signal to this process from inside the run at a chosen env step (through
the real handlers), so they are deterministic and fast; the subprocess tests send it from outside.
"""
from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from agents.parallel import InlineSource
from plmr_cli.errors import Stopped
from plmr_cli.main import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")

CONFIG = """env_id = "Pendulum-v1"
steps = 300
seed = 4
eval_every = 100
eval_episodes = 1
checkpoint_every = 0
[ddpg]
learning_starts = 40
buffer_size = 1000
batch_size = 16
hidden = [16, 16]
action_hidden = 16
"""


def _rows(folder: Path, name: str) -> list[dict]:
    with open(folder / name) as fh:
        return [{k: v for k, v in r.items() if "wall" not in k} for r in csv.DictReader(fh)]


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err and len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def _signal_at_step(monkeypatch, step: int, signum: int) -> None:
    """Send ``signum`` to this process when the in-process source has delivered ``step`` env steps."""
    poll = InlineSource.poll

    def poll_then_signal(self, max_items, timeout=0.0):
        polled = poll(self, max_items, timeout)
        if self.env_steps == step:
            os.kill(os.getpid(), signum)
        return polled

    monkeypatch.setattr(InlineSource, "poll", poll_then_signal)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("full")
    (folder / "run.toml").write_text(CONFIG)
    assert main(["train", "--config", str(folder / "run.toml"), "--out", str(folder / "run"), "-q"]) == 0
    return folder / "run"


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_saves_a_checkpoint_and_resume_matches_uninterrupted(tmp_path, capsys, monkeypatch, uninterrupted,
                                                                     signum, code):
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG)
    out = tmp_path / "run"
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    with monkeypatch.context() as m:
        _signal_at_step(m, 137, signum)  # mid-episode (Pendulum episodes are 200 steps), between evaluations
        assert main(["train", "--config", str(cfg), "--out", str(out), "-q"]) == code
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before  # handlers restored
    err = _one_line(capsys)
    assert signal.Signals(signum).name in err and "137/300 steps" in err
    assert "resume.pt" in err and "--resume" in err
    assert (out / "resume.pt").is_file() and (out / "agent.pt").is_file()
    assert not (out / "summary.json").exists() and not (out / ".plmr.lock").exists()

    assert main(["train", "--out", str(out), "--resume", "-q"]) == 0
    for name in ("episodes.csv", "eval.csv"):
        assert _rows(out, name) == _rows(uninterrupted, name), name


def test_signal_before_the_first_step_says_nothing_to_save(tmp_path, capsys, monkeypatch):
    from agents.replay import ReplayBuffer

    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG)
    out = tmp_path / "run"
    real = ReplayBuffer.for_spaces.__func__

    def signal_while_building(cls, *args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)
        return real(cls, *args, **kwargs)

    monkeypatch.setattr(ReplayBuffer, "for_spaces", classmethod(signal_while_building))
    assert main(["train", "--config", str(cfg), "--out", str(out), "-q"]) == 130
    err = _one_line(capsys)
    assert "SIGINT" in err and "nothing to save yet" in err
    assert not out.exists() or not any(out.iterdir())  # no lock, no partial files


def test_signal_during_the_step_0_evaluation_still_saves(tmp_path, capsys, monkeypatch):
    """The step-0 evaluation finishes, then the run saves before its first env step; resume goes on."""
    import agents.trainer as trainer_mod

    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG.replace("steps = 300", "steps = 60"))
    out = tmp_path / "run"
    evaluate = trainer_mod.evaluate_policy

    def signal_then_evaluate(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        return evaluate(*args, **kwargs)

    with monkeypatch.context() as m:
        m.setattr(trainer_mod, "evaluate_policy", signal_then_evaluate)
        assert main(["train", "--config", str(cfg), "--out", str(out), "-q"]) == 143
    assert "0/60 steps: saved a resumable checkpoint" in _one_line(capsys)
    assert len(_rows(out, "eval.csv")) == 1
    assert main(["train", "--out", str(out), "--resume", "-q"]) == 0
    assert [r["env_steps"] for r in _rows(out, "eval.csv")] == ["0", "60"]  # step 0 evaluated once


def test_scripted_interrupted_is_one_line_exit_130(capsys):
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    timer.start()
    try:
        code = main(["scripted", "--policy", "global", "--episodes", "100000"])
    finally:
        timer.cancel()
    assert code == 130
    err = _one_line(capsys)
    assert "interrupted" in err and "nothing to save" in err


def test_progress_lines_when_stdout_is_not_a_terminal(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PLMR_PROGRESS_EVERY", "0.05")
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG.replace("steps = 300", "steps = 250").replace("eval_every = 100", "eval_every = 0"))
    import agents.trainer as trainer_mod

    poll = InlineSource.poll

    def slow_poll(self, max_items, timeout=0.0):
        time.sleep(0.001)
        return poll(self, max_items, timeout)

    monkeypatch.setattr(InlineSource, "poll", slow_poll)
    assert trainer_mod.progress_log_interval() == 0.05
    assert main(["train", "--config", str(cfg), "--out", str(tmp_path / "run")]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("train: ")]
    assert lines, "no progress line"
    assert all("/250 steps (" in ln and "steps/s" in ln and "ETA" in ln for ln in lines), lines
    monkeypatch.setenv("PLMR_PROGRESS_EVERY", "soon")
    assert trainer_mod.progress_log_interval() == 30.0


def test_quiet_prints_no_progress_lines(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PLMR_PROGRESS_EVERY", "0.001")
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG.replace("steps = 300", "steps = 100"))
    assert main(["train", "--config", str(cfg), "--out", str(tmp_path / "run"), "-q"]) == 0
    assert capsys.readouterr().out == ""


# ---- from outside, as a user's Ctrl-C or a scheduler's SIGTERM -------------------------------------
def _plmr(*args: str) -> list[str]:
    return [sys.executable, "-c", "from plmr_cli.main import entry; entry()", *args]


def _interrupt_subprocess(cfg: Path, out: Path, signum: int, *extra: str, group: bool = False
                          ) -> subprocess.CompletedProcess:
    """Start ``plmr train``, send ``signum`` once it reports progress (the loop runs), wait for it.
    ``group``: to its whole process group, as a terminal's Ctrl-C does (workers included)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PLMR_PROGRESS_EVERY": "0.1"}
    proc = subprocess.Popen(_plmr("train", "--config", str(cfg), "--out", str(out), *extra), env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=group)
    first = proc.stdout.readline()  # the first progress line: the training loop is running
    assert first.startswith("train: "), first
    if group:
        os.killpg(proc.pid, signum)
    else:
        proc.send_signal(signum)
    stdout, stderr = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(proc.args, proc.returncode, first + stdout, stderr)


@pytest.mark.slow  # ~10 s: the subprocess imports torch first
def test_subprocess_sigint_then_resume(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG.replace("steps = 300", "steps = 1000000").replace("eval_every = 100", "eval_every = 0"))
    out = tmp_path / "run"
    done = _interrupt_subprocess(cfg, out, signal.SIGINT)
    assert done.returncode == 130, done.stderr
    err = done.stderr.strip()
    assert len(err.splitlines()) == 1 and "SIGINT" in err and "saved a resumable checkpoint" in err, err
    assert (out / "resume.pt").is_file() and not (out / ".plmr.lock").exists()
    steps = int(err.split(" at ")[1].split("/")[0])
    assert main(["train", "--out", str(out), "--resume", "--steps", str(steps + 20), "-q"]) == 0
    assert _rows(out, "eval.csv")[-1]["env_steps"] == str(steps + 20)


@pytest.mark.slow
def test_subprocess_sigterm_then_resume_to_the_end(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG.replace("steps = 300", "steps = 100000").replace("eval_every = 100", "eval_every = 0"))
    out = tmp_path / "run"
    done = _interrupt_subprocess(cfg, out, signal.SIGTERM)
    assert done.returncode == 143, done.stderr
    assert "SIGTERM" in done.stderr and "saved a resumable checkpoint" in done.stderr
    steps = int(done.stderr.split(" at ")[1].split("/")[0])
    resumed = subprocess.run(_plmr("train", "--out", str(out), "--resume", "--steps", str(steps + 50), "-q"),
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert (out / "summary.json").is_file()


@pytest.mark.slow
@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_subprocess_signal_to_the_process_group_with_workers(tmp_path, signum, code):
    """Ctrl-C reaches the workers too: they must not die first with tracebacks; the learner saves."""
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG.replace("steps = 300", "steps = 100000\nworkers = 2").replace("eval_every = 100", "eval_every = 0"))
    out = tmp_path / "run"
    done = _interrupt_subprocess(cfg, out, signum, group=True)
    assert done.returncode == code, done.stderr
    err = done.stderr.strip()
    assert len(err.splitlines()) == 1 and "saved a resumable checkpoint" in err and "approximate" in err, err
    resumed = subprocess.run(_plmr("train", "--out", str(out), "--resume", "--steps", "400", "-q"),
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr


@pytest.mark.parametrize("width", [50, 80])
def test_terminal_bar_keeps_its_total_on_a_narrow_terminal(width):
    import io

    from rich.console import Console

    from agents.trainer import _Progress

    progress = _Progress(True, 3000, "steps")
    try:
        progress.update(2973, "ep 476  return -1,234.5  success 10%  264 steps/s")
        console = Console(width=width, record=True, file=io.StringIO(), color_system=None)
        console.print(progress.bar.make_tasks_table(progress.bar.tasks))
        assert "2973/3000 steps" in console.export_text()
    finally:
        progress.close()


def test_training_interrupted_passes_except_exception_and_pickles(tmp_path):
    import pickle

    from agents.trainer import TrainingInterrupted

    exc = TrainingInterrupted(signal.SIGTERM, tmp_path / "resume.pt", 10, 100, "steps", "a note")
    assert not isinstance(exc, Exception) and exc.exit_code == 143  # a job runner's except Exception passes it on
    back = pickle.loads(pickle.dumps(exc))  # from a process pool's worker
    assert str(back) == str(exc) and back.exit_code == 143 and "a note" in str(back)


def test_a_training_interrupt_from_another_command_is_one_line(tmp_path, capsys, monkeypatch):
    """``plmr reproduce`` trains through the trainer too: its interrupt is one line with the trainer's exit code."""
    import reproductions.runner

    from agents.trainer import TrainingInterrupted

    def interrupted(*args, **kwargs):
        raise TrainingInterrupted(signal.SIGTERM, tmp_path / "cache" / "resume.pt", 5, 50, "steps")

    monkeypatch.setattr(reproductions.runner, "reproduce", interrupted)
    assert main(["reproduce", "fig4", "--preset", "smoke", "--out", str(tmp_path / "results")]) == 143
    err = _one_line(capsys)
    assert "SIGTERM at 5/50 steps" in err and "resume.pt" in err


def test_a_signal_inside_a_pymunk_callback_is_not_lost():
    """cffi prints and swallows an exception raised inside a callback from C, and pymunk's collision handlers
    are such callbacks: a Ctrl-C that arrived while one ran used to vanish (``plmr scripted`` ran on). The
    handler now sends the signal again once the world step has returned."""
    import sim2d
    from plmr_cli import main as cli

    env = sim2d.make_env("global", damper="FD-5", difficulty="low")
    previous = signal.signal(signal.SIGINT, cli._raise_stopped)
    calls = {"n": 0}
    try:
        with pytest.raises(Stopped):
            for episode in range(30):
                env.reset(seed=episode)
                world = env.unwrapped.episode.world
                begin = world._on_begin

                def signal_inside(*args, _begin=begin, **kwargs):
                    calls["n"] += 1
                    if calls["n"] == 1:
                        os.kill(os.getpid(), signal.SIGINT)  # handled while Python runs inside the callback
                    return _begin(*args, **kwargs)

                world.space.on_collision(None, None, begin=signal_inside, separate=world._on_separate)
                for _ in range(200):
                    if any(env.step(env.action_space.high)[2:4]):
                        break
                if calls["n"]:
                    time.sleep(0.5)  # the signal comes again within RESEND_DELAY_S
        assert calls["n"] >= 1
    finally:
        signal.signal(signal.SIGINT, previous)
