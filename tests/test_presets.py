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


def _plan(preset, cache_dir, settings):
    from reproductions.hierarchy import plan_policies

    return plan_policies(preset, cache_dir, settings, fig4=False)


def test_a_presets_imitation_settings_apply_over_its_global_recipe():
    """The quick preset's lighter expert (train.imitation) replaces those settings of its global recipe and keeps
    the rest of the recipe's imitation table; the paper preset, which sets none, trains the recipe's expert."""
    from reproductions.recipes import load_recipe

    recipe = load_recipe("global")["imitation"]
    quick = train_config(load_preset("quick"), "global", "FD-5", "low", 0, 8000, init="imitation")
    paper = train_config(load_preset("paper"), "global", "FD-5", "low", 0, 8000, init="imitation")
    assert (quick["imitation"]["episodes"], quick["imitation"]["dagger_rounds"]) == (200, 1)
    assert quick["imitation"]["mode_refits"] == recipe["mode_refits"]
    assert quick["imitation"]["planner"]["wide_margins"] == recipe["planner"]["wide_margins"]
    assert (paper["imitation"]["episodes"], paper["imitation"]["dagger_rounds"]) == (recipe["episodes"],
                                                                                      recipe["dagger_rounds"])
    assert (quick["ensemble"], paper["ensemble"]) == (1, 3)  # recipes/global_member.toml, recipes/global.toml


def test_paper_preset_trains_the_recipes_with_the_tightening_stages(tmp_path):
    """The paper preset's tightening: FD-5 low's first stage, a transfer of it on FD-5 high, then the reseat stage
    in both (A31, A34); each stage starts from the one before and is keyed by it, not by the cache's path."""
    from reproductions.hierarchy import single_policy_steps

    paper = load_preset("paper")
    settings = [("FD-5", "low"), ("FD-5", "high")]
    plan = _plan(paper, tmp_path / "a", settings)
    first = plan.runs["tighten:tighten_curriculum/FD-5/low/s0"]
    transfer = plan.runs["tighten:tighten_transfer/FD-5/high/s0"]
    for damper, diff, before in (("FD-5", "low", first), ("FD-5", "high", transfer)):
        reseat = plan.runs[f"tighten/{damper}/{diff}/s0"]
        assert reseat.config["train_env_kwargs"]["start"] == "reseat" and reseat.config["steps"] == 30000
        assert reseat.config["init_from"] == str(before.agent_path) and reseat.deps == (before.run_id,)
        assert plan.runs[f"master-ddqn/{damper}/{diff}/s0"].deps[-1] == reseat.run_id  # the hierarchy's is the last
    assert transfer.config["init_from"] == str(first.agent_path) and first.config.get("init_from") is None
    assert first.config["train_env_kwargs"]["start_progress"] == "adaptive"  # A28's curriculum (tighten_curriculum)
    assert plan.runs["global/FD-5/low/s0"].config["init"] == "imitation"
    assert plan.runs["approach/FD-5/low/s0"].config["env_kwargs"]["start"] == "handover"  # not a shipped lead
    # the single policy: the whole hierarchy of its setting, the global ensemble's 3 members (A35) and the
    # transfer's source included
    assert plan.runs["global/FD-5/low/s0"].config["ensemble"] == 3
    assert single_policy_steps(paper, "FD-5", "low") == 3 * 8000 + 80000 + 50000 + 30000 + 10 * 8000
    # FD-5 high's approach is a transfer of FD-5 low's (A37, settings = ["FD-5/high"]); no other setting's is
    approach = plan.runs["approach/FD-5/high/s0"]
    assert approach.config["init_from"] == str(plan.runs["approach/FD-5/low/s0"].agent_path)
    assert approach.config["steps"] == 30000 and approach.config["ddpg"]["actor_lr"] == 1e-4
    assert "approach:approach/FD-5/high/s0" not in plan.runs
    fdz = _plan(paper, tmp_path / "c", [("FDZ-5F", "high")])
    assert fdz.runs["approach/FDZ-5F/high/s0"].config.get("init_from") is None
    assert fdz.runs["tighten:tighten_transfer/FDZ-5F/high/s0"].config["init_from"]  # the tightening's still applies
    assert single_policy_steps(paper, "FD-5", "high") == single_policy_steps(paper, "FD-5", "low") + 50000 + 30000
    assert single_policy_steps(paper, "FDZ-5F", "high") == single_policy_steps(paper, "FD-5", "low") + 50000
    assert plan.runs["single/FD-5/high/s0"].config["steps"] == single_policy_steps(paper, "FD-5", "high")
    other = _plan(paper, tmp_path / "b", settings)
    assert {k: r.key for k, r in plan.runs.items()} == {k: r.key for k, r in other.runs.items()}


@pytest.mark.parametrize("train, match", [
    ({"stages": {"global": [{"recipe": "tighten_reseat", "steps": 10}]}}, "train.stages"),
    ({"stages": {"tighten": [{"recipe": "tighten_reseat", "steps": 10}]}}, "name tighten's recipe"),
    ({"recipes": {"tighten": "tighten"}, "stages": {"tighten": [{"recipe": "nope", "steps": 10}]}}, "'nope'"),
    ({"recipes": {"tighten": "tighten"}, "stages": {"tighten": [{"recipe": "tighten_reseat", "steps": 0}]}}, "steps"),
    ({"recipes": {"tighten": "tighten"},
      "transfer": {"tighten": {"source": "FD-5/medium", "recipe": "tighten_transfer", "steps": 5}}}, "FD-5/medium"),
    ({"recipes": {"tighten": "tighten"}, "stages": {"tighten": [{"recipe": "tighten_reseat", "steps": 10,
                                                                  "settings": ["FDZ-5F/hard"]}]}}, "FDZ-5F/hard"),
])
def test_bad_stages_are_refused_in_one_line(train, match):
    data = load_preset("quick").model_dump(by_alias=True)
    data["train"].update({"recipes": {}, "stages": {}, "transfer": {}, **train})
    with pytest.raises(PresetError, match=match) as err:
        parse_preset(data)
    assert "\n" not in str(err.value)


def test_a_staged_tightening_trains_each_stage_from_the_one_before(tmp_path):
    """The stage chain runs: FD-5 low's first stage, FD-5 high's transfer of it, then its reseat stage, each
    starting from the agent.pt of the run before (recorded with its hash), on tiny budgets."""
    import hashlib

    from agents.checkpoint import load_meta
    from reproductions.cache import train_cached

    data = load_preset("smoke").model_dump(by_alias=True)
    data["train"].update({"recipes": {"tighten": "tighten"},
                          "stages": {"tighten": [{"recipe": "tighten_reseat", "steps": 60}]},
                          "transfer": {"tighten": {"source": "FD-5/low", "recipe": "tighten_transfer", "steps": 60}},
                          "train_difficulty": "each"})
    preset = parse_preset(data)
    plan = _plan(preset, tmp_path, [("FD-5", "high")])
    chain = ["tighten:tighten/FD-5/low/s0", "tighten:tighten_transfer/FD-5/high/s0", "tighten/FD-5/high/s0"]
    assert [r for r in plan.runs if r.startswith("tighten")] == chain
    for rid in chain:
        run = plan.runs[rid]
        cfg = {**run.config, "eval_every": 0, "eval_episodes": 0, "env_kwargs": {}}  # no evaluation episodes here
        assert train_cached(cfg, run.folder)["env_steps"] == run.config["steps"]
    for before, after in zip(chain, chain[1:]):
        meta = load_meta(plan.runs[after].agent_path)["extra"]
        source = plan.runs[before].agent_path
        assert meta["init_from"]["path"] == str(source)
        assert meta["init_from"]["sha256"] == hashlib.sha256(source.read_bytes()).hexdigest()


def test_reproduce_dry_run_prints_the_plan_and_writes_nothing(tmp_path, capsys):
    from plmr_cli.main import main

    out = tmp_path / "results"
    assert main(["reproduce", "all", "--preset", "paper", "--dry-run", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "preset 'paper'" in text and "5 seed(s)" in text and "first estimate" in text
    assert "train tighten steps: 40 job(s)" in text  # 4 settings x 5 seeds x 2 stages (first/transfer, reseat)
    assert not out.exists()


def test_first_seed_and_settings_train_other_seeds_of_the_chosen_settings_only(tmp_path, capsys):
    """``--first-seed 10 --seeds 2 --damper FD-5 --difficulty low``: seeds 10 and 11 of FD-5 low and nothing
    else; the global ensemble's members 10, 12, 14 and 11, 13, 15 are disjoint from each other and from seeds 0-9;
    Fig. 5 keeps its place among the training seeds; the shipped-policy mode refuses another first seed."""
    from plmr_cli.main import main

    paper = load_preset("paper").with_overrides(seeds=2, first_seed=10, dampers=["FD-5"], difficulties=["low"])
    assert list(paper.seed_range) == [10, 11] and paper.fig5.training_seed == 10
    plan = _plan(paper, tmp_path / "a", [("FD-5", "low")])
    seeds = {r.seed for r in plan.runs.values()}
    assert seeds == {10, 11} and {r.damper for r in plan.runs.values()} == {"FD-5"}
    members = sorted(s + j * plan.runs[f"global/FD-5/low/s{s}"].config["ensemble_seed_stride"]
                     for s in (10, 11) for j in range(3))
    assert members == list(range(10, 16))
    assert load_preset("paper").with_overrides(seeds=3).fig5.training_seed == 0  # unchanged default
    with pytest.raises(ValueError, match="training_seed"):
        parse_preset({**load_preset("paper").model_dump(by_alias=True), "first_seed": 4})
    out = tmp_path / "results"
    assert main(["reproduce", "table2", "--preset", "paper", "--seeds", "2", "--first-seed", "10", "--damper", "FD-5",
                 "--difficulty", "low", "--dry-run", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "2 seed(s)" in text and "train tighten steps: 4 job(s)" in text and not out.exists()
    assert main(["reproduce", "table2", "--first-seed", "3", "--policies", "results/policies"]) == 2
    assert "invalid --first-seed 3" in capsys.readouterr().err
