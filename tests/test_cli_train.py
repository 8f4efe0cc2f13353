"""``plmr train`` / ``plmr evaluate`` through the real entry point (exit codes, one-line errors)."""
from __future__ import annotations

import json

import pytest

from plmr_cli.main import main

TOML = """env_id = "Pendulum-v1"
steps = 250
eval_every = 0
eval_episodes = 1
[ddpg]
learning_starts = 100
buffer_size = 2000
"""


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err, err
    return err


@pytest.mark.parametrize("command", ["train", "evaluate"])
def test_help(command, capsys):
    assert main([command, "--help"]) == 0
    out = capsys.readouterr().out
    assert "Usage" in out and ("--workers" in out if command == "train" else "checkpoint" in out.lower())


def test_tiny_train_then_evaluate(tmp_path, capsys):
    cfg = tmp_path / "run.toml"
    cfg.write_text(TOML)
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--out", str(out), "--seed", "2", "--quiet"]) == 0
    assert (out / "agent.pt").is_file() and (out / "episodes.csv").is_file()
    assert json.loads((out / "config.json").read_text())["seed"] == 2
    capsys.readouterr()
    assert main(["train", "--out", str(out), "--resume", "--steps", "300", "--quiet"]) == 0
    assert json.loads((out / "summary.json").read_text())["env_steps"] == 300
    assert main(["evaluate", str(out / "agent.pt"), "--episodes", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["episodes"] == 2 and result["env_id"] == "Pendulum-v1" and len(result["rows"]) == 2
    assert result["actor"] == "online"
    assert main(["evaluate", str(out / "agent.pt"), "--episodes", "2", "--json", "--actor", "target"]) == 0
    target = json.loads(capsys.readouterr().out)
    assert target["actor"] == "target" and target["return_mean"] != result["return_mean"]  # another actor
    assert main(["evaluate", str(out / "agent.pt"), "--difficulty", "high"]) == 2  # no plmr task to change
    assert "--difficulty: allowed only for a checkpoint of a plmr env" in _one_line_error(capsys)
    assert main(["evaluate", str(out / "resume.pt")]) == 2  # not an agent checkpoint
    assert "not a plmr agent checkpoint" in _one_line_error(capsys)
    assert main(["train", "--config", str(cfg), "--out", str(out), "--quiet"]) == 2  # already holds a run
    assert "--resume" in _one_line_error(capsys)


def test_evaluate_a_shipped_policy_on_another_difficulty_and_wind(capsys):
    shipped = "results/policies/tighten/FD-5-low-s0.pt"
    results = {}
    for extra in ([], ["--difficulty", "high", "--beaufort", "0"], ["--difficulty", "high", "--beaufort", "5"]):
        assert main(["evaluate", shipped, "--episodes", "2", "--seed", "7", "--json", *extra]) == 0
        results[" ".join(extra)] = json.loads(capsys.readouterr().out)
    plain, calm, storm = results.values()
    assert plain["difficulty"] == "low" and "beaufort" not in plain
    assert calm["difficulty"] == storm["difficulty"] == "high"
    assert (calm["beaufort"], calm["wind_speed_ms"], storm["wind_speed_ms"]) == (0, 0.0, 9.35)
    assert calm["return_mean"] != storm["return_mean"] != plain["return_mean"]  # the task really changed


@pytest.mark.parametrize(("argv", "needle"), [
    (["evaluate", "results/policies/tighten/FD-5-low-s0.pt", "--beaufort", "6"], "--beaufort"),
    (["evaluate", "results/policies/tighten/FD-5-low-s0.pt", "--difficulty", "extreme"], "--difficulty"),
    (["train", "--workers", "65"], "--workers"),
    (["train", "--policy", "walk"], "--policy"),
    (["train", "--algo", "ppo"], "--algo"),
    (["train", "--sub-policy", "bogus"], "--sub-policy"),
    (["train", "--policy", "approach", "--init", "imitation", "--out", "{tmp}/x"], "global policy only"),
    (["evaluate", "{tmp}/missing.pt"], "cannot be read"),
])
def test_bad_values_exit_2_with_one_line(argv, needle, tmp_path, capsys):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert main(argv) == 2
    assert needle in _one_line_error(capsys)


def test_bad_config_file_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("workers = 0\n")
    assert main(["train", "--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = _one_line_error(capsys)
    assert "bad.toml" in err and "'workers'" in err and "0" in err


def test_unwritable_output_folder_exit_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    cfg = tmp_path / "run.toml"
    cfg.write_text(TOML)
    assert main(["train", "--config", str(cfg), "--out", str(blocker / "sub")]) == 2
    assert "output folder" in _one_line_error(capsys)


def test_init_imitation_without_the_module_is_one_line(tmp_path, capsys):
    import importlib.util

    if importlib.util.find_spec("agents.imitation") is not None:
        pytest.skip("agents.imitation exists: the hook is exercised by its own tests")
    try:
        import sim2d

        sim2d.make_env("global").close()
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"sim2d cannot build its envs yet ({type(exc).__name__})")
    argv = ["train", "--policy", "global", "--init", "imitation", "--steps", "5", "--out", str(tmp_path / "x")]
    assert main(argv) == 2
    assert "agents.imitation" in _one_line_error(capsys)


@pytest.mark.parametrize("line, needles", [
    ('train_env_kwargs = {"start_distance" = [0.2, 0.1]}', ("train_env_kwargs", "0.2")),
    ('[env_kwargs]\nbogus = 1', ("env_kwargs", "bogus")),
])
def test_env_kwargs_an_env_refuses_exit_2_with_one_line(tmp_path, capsys, line, needles):
    cfg = tmp_path / "run.toml"
    cfg.write_text(f'policy = "approach"\nsteps = 5\n{line}\n')
    out = tmp_path / "o"
    assert main(["train", "--config", str(cfg), "--out", str(out)]) == 2
    err = _one_line_error(capsys)
    assert all(n in err for n in needles), err
    assert not (out / "resume.pt").exists()


def test_init_imitation_reports_the_expert_phase_on_stderr(tmp_path, capsys, monkeypatch):
    """A cold expert cache costs tens of minutes before the first DDPG step: ``plmr train --init imitation``
    says what it is doing (the phases) and how far the planner's roll-outs are, in a log as on a terminal."""
    monkeypatch.setenv("PLMR_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("PLMR_PROGRESS_EVERY", "0.000001")
    cfg = tmp_path / "run.toml"
    cfg.write_text('policy = "global"\ninit = "imitation"\nsteps = 5\neval_every = 0\n[ddpg]\nlearning_starts = 2\n'
                   "bc_alpha = 0.0\nactor_warmup_updates = 0\n[imitation]\nepisodes = 2\ndagger_rounds = 0\n"
                   "epochs = 1\ncritic_steps = 0\nmode_refits = 0\nreplay_demos = false\n")
    assert main(["train", "--config", str(cfg), "--workers", "1", "--out", str(tmp_path / "run")]) == 0
    err = capsys.readouterr().err
    assert "imitation: dataset of 2 planner-expert episodes" in err, err
    assert "imitation: expert dataset (planner roll-outs): 2/2 episodes (100%)" in err, err
    capsys.readouterr()
    assert main(["train", "--config", str(cfg), "--workers", "1", "--quiet", "--out", str(tmp_path / "again")]) == 0
    assert "imitation:" not in capsys.readouterr().err
