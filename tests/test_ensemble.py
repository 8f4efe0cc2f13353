"""The mean-action ensemble of DDPG actors (agents.ensemble, A35): it acts as the mean of its members, loads
through the ordinary checkpoint path (so `plmr evaluate` and a master's sub-policy slot run it), and refuses
members that do not belong together."""
from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from agents.checkpoint import CheckpointError, load_agent, load_policy
from agents.ensemble import EnsemblePolicy, export_ensemble
from agents.export import export_policy


@pytest.fixture(scope="module")
def tighten_runs(tmp_path_factory):
    """Two tiny tighten runs at seeds 0 and 1, and one tighten run of another recipe (its batch size)."""
    from agents.run_config import make_config
    from agents.trainer import build_trainer

    root = tmp_path_factory.mktemp("ens")
    runs = {}
    for name, seed, batch in (("a", 0, 8), ("b", 1, 8), ("other", 2, 16)):
        cfg = make_config(overrides={"policy": "tighten", "steps": 30, "seed": seed, "eval_every": 0,
                                     "eval_episodes": 0, "ddpg": {"learning_starts": 10, "batch_size": batch}})
        build_trainer(cfg, root / name, quiet=True).run()
        runs[name] = root / name
    return runs


def _members(runs, tmp_path, names=("a", "b"), actors=("online", "target")):
    return [export_policy(runs[n] / "agent.pt", tmp_path / f"{n}.pt", actor=a) for n, a in zip(names, actors)]


def test_ensemble_acts_as_the_mean_of_its_members(tighten_runs, tmp_path):
    paths = _members(tighten_runs, tmp_path)
    out = export_ensemble(paths, tmp_path / "ens.pt", seed=7)
    ens = load_policy(out, expect_policy="tighten")
    assert isinstance(ens, EnsemblePolicy) and ens.seed == 7 and ens.member_seeds == [0, 1]
    members = [load_policy(p) for p in paths]
    assert ens.trained_env_kwargs == members[0].trained_env_kwargs
    obs = np.random.default_rng(3).normal(size=(6, 34)).astype(np.float32)
    for o in obs:
        want = (np.float64(members[0].predict(o)) + np.float64(members[1].predict(o))) / 2
        got = ens.predict(o)
        assert got.dtype == np.float32
        np.testing.assert_array_equal(got, want.astype(np.float32))
    batch = ens.predict(obs)
    np.testing.assert_allclose(batch, np.stack([ens.predict(o) for o in obs]), rtol=0, atol=1e-6)  # batched matmul
    one = members[0].predict(obs[0])
    assert not np.array_equal(one, members[1].predict(obs[0])), "the members should differ"


def test_ensemble_refuses_members_that_do_not_belong_together(tighten_runs, tmp_path):
    a, b = _members(tighten_runs, tmp_path)
    other = export_policy(tighten_runs["other"] / "agent.pt", tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="config_hash"):
        export_ensemble([a, other], tmp_path / "x.pt", seed=0)
    with pytest.raises(CheckpointError, match="at least 2"):
        export_ensemble([a], tmp_path / "x.pt", seed=0)
    with pytest.raises(CheckpointError, match="repeated"):
        export_ensemble([a, a], tmp_path / "x.pt", seed=0)
    assert not (tmp_path / "x.pt").exists()
    # a trainer checkpoint brings its online actor (or the target actor when asked)
    for actor in ("online", "target"):
        b_small = export_policy(tighten_runs["b"] / "agent.pt", tmp_path / f"b-{actor}.pt", actor=actor)
        mixed = load_policy(export_ensemble([a, tighten_runs["b"] / "agent.pt"], tmp_path / "mixed.pt", seed=0,
                                            actor=actor))
        small = load_policy(export_ensemble([a, b_small], tmp_path / "small.pt", seed=0))
        obs = np.random.default_rng(1).normal(size=34).astype(np.float32)
        np.testing.assert_array_equal(mixed.predict(obs), small.predict(obs))


def test_an_ensemble_grows_by_new_members(tighten_runs, tmp_path):
    """An ensemble checkpoint as a member brings all its members: {a, b} + c acts as {a, b, c}, keeps their seeds and
    provenance, and a seed already in it is refused."""
    from agents.run_config import make_config
    from agents.trainer import build_trainer

    cfg = make_config(overrides={"policy": "tighten", "steps": 30, "seed": 5, "eval_every": 0, "eval_episodes": 0,
                                 "ddpg": {"learning_starts": 10, "batch_size": 8}})
    build_trainer(cfg, tmp_path / "c", quiet=True).run()
    a, b = _members(tighten_runs, tmp_path)
    c = export_policy(tmp_path / "c" / "agent.pt", tmp_path / "c.pt")
    pair = export_ensemble([a, b], tmp_path / "pair.pt", seed=0)
    grown = export_ensemble([pair, c], tmp_path / "grown.pt", seed=0)
    flat = export_ensemble([a, b, c], tmp_path / "flat.pt", seed=0)
    got, want = load_policy(grown), load_policy(flat)
    assert got.member_seeds == want.member_seeds == [0, 1, 5]
    assert load_agent(grown)[1]["extra"]["member_sha256"] == load_agent(flat)[1]["extra"]["member_sha256"]
    obs = np.random.default_rng(2).normal(size=(4, 34)).astype(np.float32)
    np.testing.assert_array_equal(got.predict(obs), want.predict(obs))
    with pytest.raises(CheckpointError, match="distinct training seeds"):
        export_ensemble([pair, a], tmp_path / "x.pt", seed=0)
    assert not (tmp_path / "x.pt").exists()


def test_ensemble_checkpoint_is_checked_like_any_other(tighten_runs, tmp_path):
    out = export_ensemble(_members(tighten_runs, tmp_path), tmp_path / "ens.pt", seed=0)
    raw = bytearray(out.read_bytes())
    raw[-20] ^= 0xFF
    (tmp_path / "bad.pt").write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match="corrupt"):
        load_agent(tmp_path / "bad.pt")
    with pytest.raises(CheckpointError, match="expected 'global'"):
        load_agent(out, expect_policy="global")


def test_cli_evaluates_and_ships_an_ensemble(tighten_runs, tmp_path, capsys):
    from plmr_cli.main import app, main

    runner = CliRunner()
    out = export_ensemble(_members(tighten_runs, tmp_path), tmp_path / "ens.pt", seed=0)
    res = runner.invoke(app, ["evaluate", str(out), "--episodes", "2", "--seed", "5", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.output)["algo"] == "ensemble"
    capsys.readouterr()
    assert main(["evaluate", str(out), "--episodes", "2", "--actor", "target"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "allowed only for a DDPG checkpoint" in err

    to = tmp_path / "shipped"
    res = runner.invoke(app, ["policies", "ensemble", str(tighten_runs["a"]), str(tighten_runs["b"]),
                              "--policy", "tighten", "--damper", "FD-5", "--difficulty", "low", "--seed", "4",
                              "--to", str(to)])
    assert res.exit_code == 0, res.output
    row = (to / "index.csv").read_text().splitlines()[1].split(",")
    assert row[:4] == ["tighten", "FD-5", "low", "4"] and "ensemble" in row
    assert load_policy(to / "tighten" / "FD-5-low-s4.pt").member_seeds == [0, 1]
    # a shipped checkpoint as a member, replaced by the ensemble it joins
    member = to / "tighten" / "FD-5-low-s9.pt"
    member.write_bytes(export_policy(tighten_runs["a"] / "agent.pt", tmp_path / "a-online.pt").read_bytes())
    assert main(["policies", "ensemble", str(member), str(tighten_runs["b"]), "--policy", "tighten", "--damper",
                 "FD-5", "--difficulty", "low", "--seed", "9", "--to", str(to)]) == 0
    assert load_policy(member).member_seeds == [0, 1]
    assert main(["policies", "ensemble", str(member), str(tighten_runs["b"]), "--policy", "global", "--damper",
                 "FD-5", "--difficulty", "low", "--seed", "9", "--to", str(to)]) == 2
    assert "allowed 'global'" in capsys.readouterr().err
    before = (to / "index.csv").read_bytes()
    assert main(["policies", "ensemble", str(tighten_runs["a"]), "--policy", "tighten", "--damper", "FD-5",
                 "--difficulty", "low", "--seed", "4", "--to", str(to)]) == 2
    assert "allowed 2 or more runs" in capsys.readouterr().err
    assert main(["policies", "ensemble", str(tighten_runs["a"]), str(tmp_path / "nowhere"), "--policy", "tighten",
                 "--damper", "FD-5", "--difficulty", "low", "--seed", "4", "--to", str(to)]) == 2
    assert "nowhere" in capsys.readouterr().err
    assert (to / "index.csv").read_bytes() == before


def test_stored_members_bring_their_budgets_from_their_listing(tighten_runs, tmp_path, capsys):
    """Member checkpoints kept outside the index (trained apart, not shipped) carry their validation and budget in
    a members.json beside them; the ensemble's row sums them, and a broken listing is a one-line error."""
    from plmr_cli.main import main

    stored = tmp_path / "members" / "tighten"
    stored.mkdir(parents=True)
    files = [export_policy(tighten_runs[n] / "agent.pt", stored / f"FD-5-low-s{i}.pt") for i, n in enumerate("ab")]
    listing = [{"path": str(f), "validation_success": "0.5", "train_env_steps": "30", "train_wall_s": "1.5"}
               for f in files]
    (tmp_path / "members" / "members.json").write_text(json.dumps(listing))
    to = tmp_path / "shipped"
    assert main(["policies", "ensemble", *map(str, files), "--policy", "tighten", "--damper", "FD-5",
                 "--difficulty", "low", "--seed", "0", "--to", str(to)]) == 0
    assert "seed 0 online 0.50, seed 1 online 0.50" in capsys.readouterr().out
    header, row = [line.split(",") for line in (to / "index.csv").read_text().splitlines()]
    entry = dict(zip(header, row))
    assert (entry["train_env_steps"], entry["train_wall_s"]) == ("60", "3")
    (tmp_path / "members" / "members.json").write_text("{not json")
    assert main(["policies", "ensemble", *map(str, files), "--policy", "tighten", "--damper", "FD-5",
                 "--difficulty", "low", "--seed", "0", "--to", str(to)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "invalid member listing" in err


def test_an_ensemble_run_trains_its_members_and_resumes(tmp_path, capsys):
    """``ensemble = 2`` in a run config: two member runs at seed and seed + stride, one ensemble agent.pt that
    acts as the mean of the members' online actors; a member is the run it would be alone."""
    from agents.run_config import ConfigError, make_config
    from agents.trainer import build_trainer
    from plmr_cli.main import main

    over = {"policy": "tighten", "steps": 30, "seed": 3, "eval_every": 0, "eval_episodes": 0,
            "ddpg": {"learning_starts": 10, "batch_size": 8}}
    cfg = make_config(overrides={**over, "ensemble": 2, "ensemble_seed_stride": 10})
    summary = build_trainer(cfg, tmp_path / "ens", quiet=True).run()
    assert summary["member_seeds"] == [3, 13] and summary["env_steps"] == 60
    ens = load_policy(tmp_path / "ens" / "agent.pt")
    alone = tmp_path / "alone"
    build_trainer(make_config(overrides={**over, "seed": 13}), alone, quiet=True).run()
    solo = load_policy(alone / "agent.pt")
    member = load_policy(tmp_path / "ens" / "members" / "s13" / "agent.pt")
    obs = np.random.default_rng(0).normal(size=34).astype(np.float32)
    np.testing.assert_array_equal(member.predict(obs), solo.predict(obs))
    first = load_policy(tmp_path / "ens" / "members" / "s3" / "agent.pt")
    want = ((np.float64(first.predict(obs)) + np.float64(member.predict(obs))) / 2).astype(np.float32)
    np.testing.assert_array_equal(ens.predict(obs), want)

    # an interrupted ensemble: the second member lost; --resume trains only it again
    import shutil

    shutil.rmtree(tmp_path / "ens" / "members" / "s13")
    (tmp_path / "ens" / "agent.pt").unlink()
    kept = (tmp_path / "ens" / "members" / "s3" / "agent.pt").read_bytes()
    assert main(["train", "--config", str(tmp_path / "ens" / "config.toml"), "--out", str(tmp_path / "ens"),
                 "--resume", "-q"]) == 0
    assert (tmp_path / "ens" / "members" / "s3" / "agent.pt").read_bytes() == kept
    np.testing.assert_array_equal(load_policy(tmp_path / "ens" / "agent.pt").predict(obs), want)

    with pytest.raises(ConfigError, match="ensemble"):
        make_config(overrides={**over, "policy": "master", "algo": "ddqn", "ensemble": 2,
                               "sub_policies": {"global": "g", "approach": "a", "tighten": "t"}})
    capsys.readouterr()
    assert main(["train", "--config", str(tmp_path / "ens" / "config.toml"), "--seeds", "0,1",
                 "--out", str(tmp_path / "batch")]) == 2
    assert "ensemble" in capsys.readouterr().err


def test_a_preset_whose_recipe_is_an_ensemble_counts_and_seeds_its_members(monkeypatch):
    """A recipe with ``ensemble = 3`` (A35): the preset's runs get disjoint members (stride = its seed count),
    their cost and env steps count every member, and the single policy's budget includes them."""
    import reproductions.recipes as recipes
    from reproductions.hierarchy import ensemble_size, plan_policies, single_policy_steps, sub_policy_steps
    from reproductions.preset import load_preset

    paper = load_preset("paper")
    original, size = recipes.load_recipe, {"global": 1}
    monkeypatch.setattr(recipes, "load_recipe",
                        lambda name: {**original(name), "ensemble": size[name]} if name in size else original(name))
    before = single_policy_steps(paper)
    size["global"] = 3
    assert ensemble_size(paper, "global") == 3 and ensemble_size(paper, "approach") == 1
    assert sub_policy_steps(paper, "global", "FD-5", "low") == 3 * paper.budgets.global_
    assert single_policy_steps(paper) == before + 2 * paper.budgets.global_
    from pathlib import Path

    plan = plan_policies(paper, Path("/nonexistent-cache"), [("FD-5", "low")], fig4=False)
    runs = [r for r in plan.runs.values() if r.role == "global"]
    assert sorted(r.seed for r in runs) == list(range(paper.seeds))
    for r in runs:
        assert r.config["ensemble"] == 3 and r.config["ensemble_seed_stride"] == paper.seeds
        assert r.unit_count == 3 * paper.budgets.global_
    members = [r.seed + j * paper.seeds for r in runs for j in range(3)]
    assert len(set(members)) == len(members)


def test_ship_exports_an_ensemble_run_member_by_member(tmp_path):
    """`plmr policies ship` of an ensemble run (ensemble = 2) ships the ensemble of its members' actors."""
    from agents.run_config import make_config
    from agents.trainer import build_trainer
    from plmr_cli.main import main

    cfg = make_config(overrides={"policy": "tighten", "steps": 30, "seed": 1, "eval_every": 0, "eval_episodes": 0,
                                 "ensemble": 2, "ddpg": {"learning_starts": 10, "batch_size": 8}})
    build_trainer(cfg, tmp_path / "run", quiet=True).run()
    to = tmp_path / "shipped"
    assert main(["policies", "ship", str(tmp_path / "run"), "--policy", "tighten", "--damper", "FD-5",
                 "--difficulty", "low", "--seed", "1", "--to", str(to)]) == 0
    shipped = load_policy(to / "tighten" / "FD-5-low-s1.pt")
    assert isinstance(shipped, EnsemblePolicy) and shipped.member_seeds == [1, 1001]
    assert "ensemble" in (to / "index.csv").read_text().splitlines()[1].split(",")


def test_a_run_from_before_the_ensemble_fields_still_resumes(tmp_path):
    """resume.pt of a run whose config predates ``ensemble`` (no such keys) resumes: a missing key means its
    default."""
    import torch

    from agents.run_config import make_config
    from agents.trainer import build_trainer

    over = {"policy": "tighten", "steps": 20, "eval_every": 0, "eval_episodes": 0, "checkpoint_every": 10,
            "ddpg": {"learning_starts": 5, "batch_size": 8}}
    build_trainer(make_config(overrides=over), tmp_path / "run", quiet=True).run()
    path = tmp_path / "run" / "resume.pt"
    state = torch.load(path, weights_only=False)
    for key in ("ensemble", "ensemble_seed_stride"):
        state["config"].pop(key)
    torch.save(state, path)
    summary = build_trainer(make_config(overrides={**over, "steps": 30}), tmp_path / "run", resume=True,
                            quiet=True).run()
    assert summary["env_steps"] == 30
