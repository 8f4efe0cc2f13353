"""Shipped presets: every one loads, and the assisted preset gives both architectures the same expert help."""
from __future__ import annotations

import pytest

from reproductions.hierarchy import SCRIPTED_INIT_POLICIES, train_config
from reproductions.preset import PRESET_NAMES, PresetError, load_preset, parse_preset


@pytest.mark.parametrize("name", PRESET_NAMES)
def test_every_shipped_preset_loads(name):
    assert load_preset(name).name == name


def test_assisted_preset_clones_the_scripted_controller_for_locals_and_single_only():
    assisted, quick = load_preset("assisted"), load_preset("quick")
    for policy in ("global", "approach", "tighten", "single"):
        cfg = train_config(assisted, policy, "FD-5", "high", 0, 100)
        assert cfg["init"] == ("scripted" if policy in SCRIPTED_INIT_POLICIES else "none")
        assert train_config(quick, policy, "FD-5", "high", 0, 100)["init"] == "none"
    single = train_config(assisted, "single", "FD-5", "high", 0, 100)
    approach = train_config(assisted, "approach", "FD-5", "high", 0, 100)
    for key in ("demo_episodes", "imitation"):
        assert single[key] == approach[key]  # same cloning effort for both architectures
    assert single["ddpg"]["bc_alpha"] == approach["ddpg"]["bc_alpha"] == 0.1


def test_operation_policy_rejects_unknown_keys():
    data = load_preset("quick").model_dump(by_alias=True)
    data["train"]["operation_policy"] = {"demos": 3}
    with pytest.raises(PresetError, match="operation_policy"):
        parse_preset(data)


def test_cli_preset_choices_are_the_shipped_presets():
    """The CLI keeps its own enum (reproductions.preset is imported lazily, ~0.2 s): it must list the same names."""
    from plmr_cli.reproduce_cmd import PresetName

    assert [p.value for p in PresetName] == list(PRESET_NAMES)
