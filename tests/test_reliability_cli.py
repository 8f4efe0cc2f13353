"""Issue 19, bad inputs found by trying the CLI as a new user would: each ends in one line on stderr
naming the bad value and what is allowed, a non-zero exit, no traceback, no lock or partial file left
behind and nothing already written changed."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest
import torch

from plmr_cli.main import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")

PENDULUM = """env_id = "Pendulum-v1"
steps = 120
eval_every = 0
eval_episodes = 1
[ddpg]
learning_starts = 50
buffer_size = 500
batch_size = 16
hidden = [16, 16]
action_hidden = 16
"""


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err and len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


def _listing(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())} if folder.exists() else {}


# ---- 1. config content that cannot be decoded ---------------------------------------------------------
def test_binary_config_is_one_line_exit_2(tmp_path, capsys):
    binary = tmp_path / "weights.bin"
    binary.write_bytes(bytes(range(256)) * 4)
    out = tmp_path / "run"
    assert main(["train", "--config", str(binary), "--out", str(out)]) == 2
    err = _one_line(capsys)
    assert "weights.bin" in err and "UTF-8" in err
    assert not out.exists()


def test_unreadable_config_json_on_resume_is_one_line(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.json").write_bytes(b"\xff\xfe garbage")
    assert main(["train", "--out", str(out), "--resume"]) == 2
    assert "config.json" in _one_line(capsys)


# ---- 2. sizes that cannot be allocated and absurd hyperparameters -------------------------------------
@pytest.mark.parametrize(("line", "needles"), [
    ("buffer_size = 1000000000000", ("ddpg.buffer_size", "1000000000000", "100000000")),
    ("critic_lr = inf", ("ddpg.critic_lr", "inf", "(0, 1]")),
    ("actor_lr = 1e300", ("ddpg.actor_lr", "1e+300", "(0, 1]")),
    ("critic_lr = 2.0", ("ddpg.critic_lr", "2.0", "(0, 1]")),
    ("batch_size = 1000000000", ("ddpg.batch_size", "1000000000", "65536")),
    ("batch_size = 600", ("ddpg.batch_size", "600", "buffer_size (500)")),
    ("grad_threshold = inf", ("ddpg.grad_threshold", "inf", "finite")),
    ("l2 = nan", ("ddpg.l2", "nan")),
    ("ou_std = inf", ("ddpg.ou_std", "inf", "finite")),
    ("reward_scale = inf", ("ddpg.reward_scale", "inf", "finite")),
    ("l2 = 5.0", ("ddpg.l2", "5.0", "[0, 1]")),
    ("hidden = [16, 1000000]", ("ddpg.hidden", "1000000", "8192")),
    ("updates_per_step = 100000", ("ddpg.updates_per_step", "100000", "1000")),
    ("reward_scale = 1e300", ("ddpg.reward_scale", "1e+300", "float32")),
    ("reward_scale = 1e9", ("ddpg.reward_scale", "1000000000.0", "1e+06")),
    ("ou_std = 1000.0", ("ddpg.ou_std", "1000.0", "0..10")),
    ("ou_mean_attraction = 50.0", ("ddpg.ou_mean_attraction", "50.0", "1/sample_time")),
    ("sample_time = 100.0", ("ddpg.sample_time", "100.0", "(0, 10]")),
])
def test_absurd_hyperparameters_refused_before_any_work(tmp_path, capsys, line, needles):
    cfg = tmp_path / "run.toml"
    key = line.split("=")[0].strip()
    cfg.write_text("".join(f"{ln}\n" for ln in PENDULUM.splitlines() if ln.split("=")[0].strip() != key) + line + "\n")
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--out", str(out)]) == 2
    err = _one_line(capsys)
    assert all(n in err for n in needles), err
    assert not out.exists()  # validated before the folder, the lock or any file


def test_dqn_and_imitation_sections_are_validated_too():
    from agents.run_config import ConfigError, make_config

    with pytest.raises(ConfigError, match=r"dqn\.lr"):
        make_config(overrides={"env_id": "CartPole-v1", "algo": "dqn", "dqn": {"lr": math.inf}})
    with pytest.raises(ConfigError, match=r"dqn\.batch_size"):
        make_config(overrides={"env_id": "CartPole-v1", "algo": "dqn", "dqn": {"batch_size": 200, "buffer_size": 100}})
    with pytest.raises(ConfigError, match=r"imitation\.lr"):
        make_config(overrides={"imitation": {"lr": 10.0}})
    assert make_config(overrides={"env_id": "CartPole-v1", "algo": "dqn"}).dqn.lr == 1e-3  # the defaults pass


def test_existing_folder_unchanged_and_no_lock_left_by_a_failing_run(tmp_path, capsys, monkeypatch):
    """An error after the lock is taken (here: memory for the replay buffer) leaves the folder as it was."""
    from agents.replay import ReplayBuffer

    cfg = tmp_path / "run.toml"
    cfg.write_text(PENDULUM)
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("precious\n")
    before = _listing(out)

    def no_memory(*args, **kwargs):
        raise MemoryError("Unable to allocate 3.6 TiB")

    monkeypatch.setattr(ReplayBuffer, "for_spaces", classmethod(no_memory))
    assert main(["train", "--config", str(cfg), "--out", str(out), "-q"]) == 2
    err = _one_line(capsys)
    assert "memory" in err and "buffer_size 500" in err
    assert _listing(out) == before  # no .plmr.lock, nothing written


def test_lock_file_removed_after_a_run_and_a_second_writer_still_refused(tmp_path):
    from agents.io import OutputLocked, output_lock

    with output_lock(tmp_path / "o") as folder:
        assert (folder / ".plmr.lock").is_file()
        with pytest.raises(OutputLocked, match="in use"):
            with output_lock(folder):
                pass
    assert not (tmp_path / "o" / ".plmr.lock").exists()
    with pytest.raises(RuntimeError):
        with output_lock(tmp_path / "o"):
            raise RuntimeError("boom")
    assert list((tmp_path / "o").iterdir()) == []


# ---- 3. a checkpoint with non-finite weights ----------------------------------------------------------
def _nan_checkpoint(path: Path, env: gym.Env, policy: str, env_id: str) -> Path:
    from agents.checkpoint import save_agent
    from agents.config import DDPGConfig
    from agents.ddpg import DDPG

    cfg = DDPGConfig(hidden=(8, 8), action_hidden=8)
    agent = DDPG(env.observation_space, env.action_space, cfg, 0)
    with torch.no_grad():
        next(agent.actor.parameters()).view(-1)[0] = math.nan
    return save_agent(path, agent, policy=policy, env_id=env_id, env_kwargs={}, config=cfg)


def test_evaluate_refuses_non_finite_weights(tmp_path, capsys):
    env = gym.make("Pendulum-v1")
    path = _nan_checkpoint(tmp_path / "nan.pt", env, "global", "Pendulum-v1")
    env.close()
    assert main(["evaluate", str(path), "--episodes", "1"]) == 2
    err = _one_line(capsys)
    assert "nan.pt" in err and "non-finite" in err and "actor." in err


def test_render_refuses_non_finite_weights(tmp_path, capsys):
    import sim2d

    env = sim2d.make_env("global")
    path = _nan_checkpoint(tmp_path / "nan.pt", env, "global", sim2d.POLICY_ENV_IDS["global"])
    env.close()
    png, gif = tmp_path / "a.png", tmp_path / "a.gif"
    assert main(["render", "--controller", str(path), "--png", str(png), "--gif", str(gif), "--max-steps", "3"]) == 2
    err = _one_line(capsys)
    assert "nan.pt" in err and "non-finite" in err
    assert not png.exists() and not gif.exists()


def test_first_non_finite_names_the_tensor():
    from agents.checkpoint import first_non_finite

    state = {"a": {"w": torch.zeros(3)}, "b": [torch.ones(2), torch.tensor([1.0, math.inf])], "n": torch.arange(3)}
    assert first_non_finite(state) == "b.1"
    assert first_non_finite({"a": torch.zeros(2), "lr": 1e-3}) is None


# ---- 4. environment variables read through the libraries ---------------------------------------------
def test_bad_mplbackend_is_one_line_exit_2(tmp_path):
    """In a subprocess: matplotlib reads MPLBACKEND when it is first imported."""
    env = {**os.environ, "MPLBACKEND": "nonsense"}
    code = "import sys; from plmr_cli.main import main; sys.exit(main(sys.argv[1:]))"
    argv = ["render", "--png", str(tmp_path / "a.png"), "--gif", str(tmp_path / "a.gif"), "--max-steps", "2"]
    proc = subprocess.run([sys.executable, "-c", code, *argv], env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert "MPLBACKEND" in err and "nonsense" in err and "Agg" in err
    assert not (tmp_path / "a.png").exists()


@pytest.mark.parametrize("argv", [
    ["expert", "collect", "--episodes", "1"],
    ["expert", "evaluate", "--policy", "bc", "--episodes", "1"],
    ["train", "--policy", "global", "--init", "imitation", "--steps", "5", "--out", "{tmp}/run"],
    ["reproduce", "fig4", "--preset", "smoke", "--out", "{tmp}/results"],
])
def test_plmr_cache_dir_under_a_regular_file_is_one_line(tmp_path, capsys, monkeypatch, argv):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    monkeypatch.setenv("PLMR_CACHE_DIR", str(blocker / "cache"))
    assert main([a.replace("{tmp}", str(tmp_path)) for a in argv]) == 2
    err = _one_line(capsys)
    assert "PLMR_CACHE_DIR" in err and "a_file" in err and "not a folder" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]  # nothing created


def test_cache_option_that_is_a_file_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    assert main(["expert", "collect", "--episodes", "1", "--cache", str(blocker)]) == 2
    assert "--cache" in _one_line(capsys)


# ---- 6. smaller points ----------------------------------------------------------------------------------
@pytest.mark.parametrize(("argv", "needles"), [
    (["train", "--workers", "65"], ("--workers", "'65'", "64")),
    (["train", "--workers=0"], ("--workers", "'0'", "1")),
    (["evaluate", "x.pt", "--episodes", "0"], ("--episodes", "'0'")),
    (["scripted", "--episodes", "100001"], ("--episodes", "'100001'", "100000")),
    (["render", "--max-steps", "0"], ("--max-steps", "'0'")),
    (["reproduce", "all", "--seeds", "101"], ("--seeds", "'101'", "100")),
])
def test_range_errors_name_the_value_given(argv, needles, capsys):
    assert main(argv) == 2
    err = _one_line(capsys)
    assert all(n in err for n in needles), err


def test_sub_policy_for_a_non_master_policy_is_an_error(tmp_path, capsys):
    ckpt = tmp_path / "g.pt"
    ckpt.write_bytes(b"x")
    out = tmp_path / "run"
    assert main(["train", "--policy", "global", "--sub-policy", f"global={ckpt}", "--out", str(out)]) == 2
    err = _one_line(capsys)
    assert "--sub-policy" in err and "master" in err and "global" in err
    assert not out.exists()
    from agents.run_config import ConfigError, make_config

    with pytest.raises(ConfigError, match="only for the master"):
        make_config(overrides={"policy": "approach", "sub_policies": {"global": "g.pt"}})


def test_info_lists_the_presets_without_importing_torch():
    code = ("import sys, json; from plmr_cli.info_cmd import collect_info; d = collect_info(); "
            "print(json.dumps([d['presets'], 'torch' in sys.modules]))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    presets, torch_loaded = json.loads(proc.stdout.strip().splitlines()[-1])
    shipped = sorted(p.stem for p in (Path(__file__).parents[1] / "reproductions" / "presets").glob("*.toml"))
    assert sorted(presets) == shipped and len(shipped) >= 4
    assert not torch_loaded


def test_info_text_shows_each_preset(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert "(none)" not in out
    for name in ("smoke", "quick", "paper", "assisted"):
        assert f"  {name} " in out


def test_resuming_a_finished_run_writes_strict_json(tmp_path, capsys):
    cfg = tmp_path / "run.toml"
    cfg.write_text(PENDULUM)
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--out", str(out), "-q"]) == 0
    assert main(["train", "--out", str(out), "--resume"]) == 0  # nothing left to do
    text = (out / "summary.json").read_text()
    summary = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in summary.json"))
    assert summary["env_steps"] == 120 and summary["loop_steps_per_s"] is None
    assert not (out / ".plmr.lock").exists()
    assert "Traceback" not in capsys.readouterr().err


def test_render_checks_both_outputs_before_writing_either(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    png = tmp_path / "scene.png"
    assert main(["render", "--max-steps", "2", "--png", str(png), "--gif", str(blocker / "ep.gif")]) == 2
    err = _one_line(capsys)
    assert "--gif" in err and "a_file" in err
    assert not png.exists()


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc")
def test_unwritable_output_error_names_the_file_not_a_temp_file(tmp_path, capsys):
    from agents.io import atomic_write_bytes

    assert main(["render", "--max-steps", "2", "--png", "/proc/x.png", "--gif", str(tmp_path / "a.gif")]) == 2
    err = _one_line(capsys)
    assert "/proc/x.png" in err and ".tmp" not in err and ".probe" not in err
    with pytest.raises(OSError) as info:
        atomic_write_bytes("/proc/x.json", b"{}")
    assert info.value.filename == "/proc/x.json"


def test_expert_collect_reports_progress(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PLMR_PROGRESS_EVERY", "0.000001")
    assert main(["expert", "collect", "--episodes", "2", "--cache", str(tmp_path / "cache")]) == 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines and lines[-1].startswith("expert dataset") and "2/2 episodes (100%)" in lines[-1], lines
    assert all("ETA" in ln for ln in lines)


def test_line_progress_is_rate_limited(monkeypatch, capsys):
    from agents.progress import LineProgress

    monkeypatch.setenv("PLMR_PROGRESS_EVERY", "1000")
    progress = LineProgress("work", "items")
    for i in range(1, 10):
        progress(i, 10)
    assert capsys.readouterr().err == ""
    progress(10, 10)  # the last one always reports
    assert "10/10 items (100%)" in capsys.readouterr().err


def test_a_budget_below_learning_starts_warns_that_nothing_is_learned(tmp_path, capsys):
    cfg = tmp_path / "run.toml"
    cfg.write_text(PENDULUM)
    assert main(["train", "--config", str(cfg), "--steps", "30", "--out", str(tmp_path / "run")]) == 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "learning_starts 50" in err and "no gradient updates" in err
    assert main(["train", "--config", str(cfg), "--steps", "60", "--out", str(tmp_path / "run2")]) == 0
    assert "warning" not in capsys.readouterr().err


def test_sigterm_during_the_expert_roll_outs_ends_the_command_and_its_workers(tmp_path):
    """SIGTERM while two workers roll the planner out: the command says it was interrupted and exits 143 within
    seconds, having stopped its workers (shutdown alone let them roll out what they had queued first), and
    nothing is cached."""
    import contextlib
    import os
    import signal
    import subprocess
    import sys
    import time

    cache = tmp_path / "cache"
    cmd = [sys.executable, "-m", "plmr_cli", "expert", "collect", "--episodes", "60", "--workers", "2",
           "--difficulty", "high", "--cache", str(cache)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env={**os.environ, "PLMR_PROGRESS_EVERY": "0.000001"})
    for line in proc.stderr:  # the first progress line: the pool is running episodes
        if "expert dataset" in line:
            break
    proc.send_signal(signal.SIGTERM)  # to the command alone, as `kill PID` does
    t0 = time.monotonic()
    try:
        _, err = proc.communicate(timeout=60)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "interrupted" in err and time.monotonic() - t0 < 10, f"{time.monotonic() - t0:.0f} s after SIGTERM"
    time.sleep(0.5)
    assert not list(cache.rglob("dataset-*.npz"))
