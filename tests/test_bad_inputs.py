"""A table of bad inputs: each ends in exit code 2, one line on stderr naming the value, nothing overwritten."""
from __future__ import annotations

from pathlib import Path

import pytest

from plmr_cli.main import main


@pytest.fixture()
def files(tmp_path: Path) -> dict[str, Path]:
    out = tmp_path / "out"
    out.mkdir()
    (out / "episodes.csv").write_text("precious\n")
    bad_key = tmp_path / "bad_key.toml"
    bad_key.write_text('policy = "global"\nlearning_rat = 0.1\n')
    bad_value = tmp_path / "bad_value.toml"
    bad_value.write_text("workers = 65\n")
    not_toml = tmp_path / "not.toml"
    not_toml.write_text("this is = = not toml\n")
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x00garbage" * 10)
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    return {"out": out, "bad_key": bad_key, "bad_value": bad_value, "not_toml": not_toml,
            "corrupt": corrupt, "a_file": a_file, "missing": tmp_path / "missing.toml"}


CASES = [
    (["train", "--policy", "walk"], "walk"),
    (["train", "--policy", "global", "--damper", "FD-9"], "FD-9"),
    (["train", "--policy", "global", "--difficulty", "medium"], "medium"),
    (["train", "--policy", "master", "--algo", "ppo"], "ppo"),
    (["train", "--policy", "global", "--workers", "0"], "--workers"),
    (["train", "--policy", "global", "--seed", "-1"], "--seed"),
    (["train", "--policy", "global", "--steps", "0"], "--steps"),
    (["train", "--policy", "global", "--config", "{missing}"], "missing.toml"),
    (["train", "--policy", "global", "--config", "{bad_key}", "--out", "{out}"], "learning_rat"),
    (["train", "--policy", "global", "--config", "{bad_value}", "--out", "{out}"], "65"),
    (["train", "--policy", "global", "--config", "{not_toml}", "--out", "{out}"], "not.toml"),
    (["train", "--policy", "global", "--steps", "10", "--out", "{a_file}"], "a_file"),
    (["evaluate", "{missing}"], "missing.toml"),
    (["evaluate", "{corrupt}"], "corrupt.pt"),
    (["render", "--wind", "-1"], "-1"),
    (["render", "--damper", "FD-9"], "FD-9"),
    (["reproduce", "fig9"], "fig9"),
    (["reproduce", "all", "--preset", "huge"], "huge"),
    (["reproduce", "all", "--seeds", "0"], "--seeds"),
    (["bench", "env", "--steps", "5"], "--steps"),
    (["scripted", "--episodes", "0"], "--episodes"),
    (["scripted", "--difficulty", "extreme"], "extreme"),
    (["expert", "collect", "--damper", "FD-9"], "FD-9"),
    (["info", "--verbose"], "--verbose"),
]


@pytest.mark.parametrize("argv, fragment", CASES, ids=[" ".join(a[:3]) for a, _ in CASES])
def test_bad_input(argv, fragment, files, capsys):
    argv = [a.format(**{k: str(v) for k, v in files.items()}) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert fragment in err and "Traceback" not in err
    assert (files["out"] / "episodes.csv").read_text() == "precious\n"  # nothing overwritten


def test_table_has_at_least_twenty_cases():
    assert len(CASES) >= 20
