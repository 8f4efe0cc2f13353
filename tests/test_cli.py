"""Every command has --help; bad values end in one line on stderr with exit code 2."""
from __future__ import annotations

import json

import pytest
import typer

from plmr_cli.main import app, main


def _command_paths() -> list[list[str]]:
    root = typer.main.get_command(app)
    paths = []

    def walk(cmd, prefix):
        subs = getattr(cmd, "commands", None)
        if subs:
            for name, sub in subs.items():
                walk(sub, prefix + [name])
        else:
            paths.append(prefix)

    walk(root, [])
    return paths


def test_all_expected_commands_exist():
    names = {" ".join(p) for p in _command_paths()}
    for expected in ("info", "render", "bench env", "bench train", "train", "evaluate", "reproduce"):
        assert any(n == expected or n.startswith(expected + " ") for n in names), (expected, names)


@pytest.mark.parametrize("path", _command_paths(), ids=lambda p: " ".join(p))
def test_help(path, capsys):
    assert main([*path, "--help"]) == 0
    assert "Usage" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["bench", "env", "--steps", "5"], "--steps"),
        (["bench", "env", "--steps", "many"], "--steps"),
        (["info", "--colour"], "--colour"),
        (["no-such-command"], "no-such-command"),
        (["render", "--damper", "FD-9"], "FD-9"),
        (["render", "--difficulty", "medium"], "medium"),
    ],
)
def test_bad_values_give_one_line(argv, fragment, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and fragment in err and "Traceback" not in err


def test_info_json(capsys):
    assert main(["info", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data["dampers"]) == {"FD-5", "FDZ-5F"} and "plmr/Master-v0" in data["envs"]


def test_bench_env_json(capsys):
    assert main(["bench", "env", "--steps", "100", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["env"]
    assert {r["env"] for r in rows} >= {"plmr/GlobalAvoid-v0", "plmr/Master-v0"}
    for r in rows:
        assert r["steps_per_s"] > 0 and r["bare_steps_per_s"] > 0 and r["overhead_ratio"] > 0
        assert 0 < r["steps_per_s_with_resets"] <= r["steps_per_s"]
