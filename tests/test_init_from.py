"""``init_from`` (departure A31): a run starts from the actor of a trained checkpoint of the same policy."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from agents.checkpoint import CheckpointError, load_agent, load_meta
from agents.run_config import make_config
from agents.trainer import build_trainer
from plmr_cli.main import main

ROOT = Path(__file__).resolve().parents[1]
SOURCE = "results/policies/tighten/FD-5-low-s{seed}.pt"  # shipped, so in every clone
TINY = {"policy": "tighten", "damper": "FDZ-5F", "difficulty": "high", "steps": 30, "eval_every": 0,
        "eval_episodes": 0, "checkpoint_every": 0, "save_buffer": False,
        "ddpg": {"learning_starts": 1000, "buffer_size": 2000, "obs_norm": "indicators"}}  # as the source


def _same(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_the_run_starts_from_the_source_actor_and_records_it(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    cfg = make_config(overrides={**TINY, "seed": 1, "init_from": SOURCE})
    trainer = build_trainer(cfg, tmp_path / "run", quiet=True)
    source, _ = load_agent(SOURCE.format(seed=1))
    assert _same(trainer.agent.actor, source.actor) and _same(trainer.agent.actor_target, source.actor)
    fresh = build_trainer(make_config(overrides={**TINY, "seed": 1}), tmp_path / "fresh", quiet=True)
    assert not _same(fresh.agent.actor, source.actor)
    trainer.run()
    record = load_meta(tmp_path / "run" / "agent.pt")["extra"]["init_from"]
    assert record["path"] == SOURCE.format(seed=1)
    assert len(record["sha256"]) == 64 and record["source_damper"] == "FD-5"


@pytest.mark.parametrize(("over", "needle"), [
    ({"policy": "master", "sub_policies": {"global": "g", "approach": "a", "tighten": "t"}}, "init_from"),
    ({"policy": "global", "init": "imitation"}, "init = 'none'"),
    ({"demos": "scripted", "interface": "paper"}, "demos = 'none'"),
])
def test_incompatible_options_are_refused(over, needle):
    with pytest.raises(ValueError, match=needle):
        make_config(overrides={**TINY, "init_from": SOURCE, **over})


def test_a_checkpoint_of_another_policy_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    cfg = make_config(overrides={**TINY, "seed": 1, "init_from": "results/policies/approach/FD-5-low-s{seed}.pt"})
    with pytest.raises(CheckpointError, match="expected 'tighten'"):
        build_trainer(cfg, tmp_path / "run", quiet=True)


def test_a_checkpoint_with_another_network_is_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    cfg = make_config(overrides={**TINY, "seed": 1, "init_from": SOURCE, "ddpg": {"obs_norm": "none"}})
    with pytest.raises(ValueError, match="ddpg.obs_norm 'indicators' there, 'none' here"):
        build_trainer(cfg, tmp_path / "run", quiet=True)


def test_cli_names_a_missing_checkpoint_in_one_line(tmp_path, capsys):
    cfg = tmp_path / "run.toml"
    cfg.write_text('policy = "tighten"\nsteps = 20\neval_every = 0\ninit_from = "no/such/{damper}.pt"\n')
    out = tmp_path / "run"
    assert main(["train", "--config", str(cfg), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "no/such/FD-5.pt" in err, err
    assert not (out / "agent.pt").exists()
