"""Wiring: a run config validates without torch or the planner; one source of expert (bc_alpha) data per run."""
from __future__ import annotations

import subprocess
import sys

import pytest


def test_validating_a_run_config_imports_neither_torch_nor_the_planner():
    code = ("import sys, agents.run_config as rc\n"
            "rc.make_config(overrides={'policy': 'global', 'init': 'imitation', 'imitation': {'episodes': 5}})\n"
            "heavy = [m for m in ('torch', 'agents.expert.planner', 'agents.imitation') if m in sys.modules]\n"
            "print(heavy)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_imitation_configs_are_one_class_wherever_imported():
    from agents import imitation_config
    from agents.expert.forest import ForestConfig
    from agents.expert.planner import PlannerConfig
    from agents.imitation import ImitationConfig

    assert ImitationConfig is imitation_config.ImitationConfig
    assert PlannerConfig is imitation_config.PlannerConfig
    assert ForestConfig is imitation_config.ForestConfig


def test_expert_data_comes_from_one_option():
    from agents.run_config import make_config
    from agents.trainer import expert_data_source

    paper = {"policy": "approach", "interface": "paper"}
    assert expert_data_source(make_config(overrides=paper)) is None
    assert expert_data_source(make_config(overrides={**paper, "init": "scripted"})) == "scripted_init"
    assert expert_data_source(make_config(overrides={**paper, "demos": "scripted"})) == "scripted_demos"
    assert expert_data_source(make_config(overrides={"policy": "global", "init": "imitation"})) == "imitation"


@pytest.mark.parametrize("init", ["scripted", "imitation"])
def test_build_trainer_refuses_two_sources_of_expert_data(tmp_path, init):
    from agents.run_config import make_config
    from agents.trainer import build_trainer

    policy = "global" if init == "imitation" else "approach"
    cfg = make_config(overrides={"policy": policy, "interface": "paper", "init": init, "steps": 10,
                                 "ddpg": {"bc_alpha": 1.0}})
    cfg.demos = "scripted"  # after validation (which refuses it): nothing re-checks the combination
    with pytest.raises(ValueError, match=f"init = '{init}' and demos = 'scripted'.*set one of"):
        build_trainer(cfg, tmp_path / "run", quiet=True)
    assert not (tmp_path / "run").exists()  # refused before any work
