"""Every shipped policy (results/policies/index.csv) loads, fits its env's spaces and acts within them.

A change to an env that silently breaks a published policy (its observation layout, its action space)
fails here. Also: policy checkpoints (agents.export) act exactly like the trainer checkpoint they came from.
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

import sim2d

ROOT = Path(__file__).resolve().parents[1]
INDEX = ROOT / "results" / "policies" / "index.csv"
ROWS = list(csv.DictReader(INDEX.open())) if INDEX.is_file() else []


def test_index_has_the_published_columns_and_small_files():
    if not ROWS:
        pytest.skip("no shipped policies yet")
    from reproductions.subpolicies import INDEX_FIELDS

    assert tuple(ROWS[0]) == INDEX_FIELDS
    total = sum((ROOT / r["path"]).stat().st_size for r in ROWS)
    assert total <= 10 * 2**20, f"shipped policies take {total / 2**20:.1f} MB (allowed 10 MB)"
    assert all(not Path(r["path"]).is_absolute() for r in ROWS)


def test_readme_table_prints_counts_as_the_index_csv_does():
    from reproductions.subpolicies import readme_text

    row = {"policy": "global", "damper": "FD-5", "difficulty": "low", "seed": "0", "actor": "ensemble",
           "path": "results/policies/global/FD-5-low-s0.pt", "train_env_steps": "24000", "train_wall_s": "60"}
    table = readme_text([{**row, "heldout_episodes": 100, "heldout_success": 81.0,
                          "heldout_collision": 12.000000000000002},
                         {**row, "seed": "1", "heldout_episodes": "", "heldout_success": None}], "abc")
    assert "| 100 | 81 | 12 | 24000 | 1.0 |" in table
    assert "| ensemble |  |  |  | 24000 |" in table


@pytest.mark.parametrize("row", ROWS, ids=[r["path"] for r in ROWS])
def test_shipped_policy_fits_its_env(row, monkeypatch):
    from agents.checkpoint import load_agent, load_policy, trainer_env_factory
    from agents.trainer import EnvFactory

    monkeypatch.chdir(ROOT)  # a rollout start's lead_policy is a path relative to the repository root (A29)

    path = ROOT / row["path"]
    policy = load_policy(path, expect_policy=row["policy"])
    _, meta = load_agent(path)
    factory = trainer_env_factory(meta)
    assert factory["damper"] == row["damper"] and factory["difficulty"] == row["difficulty"]
    if row["policy"] == "master":
        for sub in factory["sub_policies"].values():
            assert not Path(sub).is_absolute() and (ROOT / sub).is_file()
        return
    env = EnvFactory(**factory)()  # as plmr evaluate builds it (a lead_policy path is loaded)
    load_agent(path, env=env)  # raises if the env's spaces differ from the checkpoint's
    obs, _ = env.reset(seed=0)
    action = np.asarray(policy.predict(obs, deterministic=True))
    assert env.action_space.contains(action.astype(np.float32))
    env.close()


def test_policy_checkpoint_acts_like_its_trainer_checkpoint(tmp_path):
    from agents.checkpoint import load_policy
    from agents.export import export_policy
    from agents.run_config import make_config
    from agents.trainer import build_trainer

    cfg = make_config(overrides={"policy": "tighten", "steps": 40, "eval_every": 0, "eval_episodes": 0,
                                 "ddpg": {"learning_starts": 10, "batch_size": 8}})
    build_trainer(cfg, tmp_path / "run", quiet=True).run()
    full = load_policy(tmp_path / "run" / "agent.pt")
    for actor in ("online", "target"):
        small = export_policy(tmp_path / "run" / "agent.pt", tmp_path / f"{actor}.pt", actor=actor)
        assert small.stat().st_size < (tmp_path / "run" / "agent.pt").stat().st_size / 4
        policy = load_policy(small)
        assert policy.trained_env_kwargs == full.trained_env_kwargs
        obs = np.random.default_rng(0).normal(size=(5, 34)).astype(np.float32)
        ref = full if actor == "online" else full.target_policy()
        for o in obs:
            np.testing.assert_array_equal(policy.predict(o, deterministic=True), ref.predict(o, deterministic=True))


def test_local_policies_are_measured_from_their_region_and_from_their_lead_s_real_hand_overs():
    from reproductions.subpolicies import headline_rows, heldout_rows, start_kwargs

    shipped = [{"policy": "global", "damper": "FD-5", "difficulty": "low", "seed": "0",
                "path": "results/policies/global/FD-5-low-s0.pt"},
               {"policy": "approach", "damper": "FD-5", "difficulty": "low", "seed": "0",
                "path": "results/policies/approach/FD-5-low-s0.pt"},
               {"policy": "tighten", "damper": "FD-5", "difficulty": "low", "seed": "1",
                "path": "results/policies/tighten/FD-5-low-s1.pt"}]
    assert start_kwargs(shipped[0], shipped, ROOT) == {"free": {}}
    approach = start_kwargs(shipped[1], shipped, Path("."))
    assert approach == {"region": {"start": "handover"},
                        "handover": {"start": "rollout", "lead_policy": "results/policies/global/FD-5-low-s0.pt",
                                     "period": "subgoal"}}
    assert start_kwargs(shipped[2], shipped, ROOT) == {"region": {"start": "seated"}}  # no approach of seed 1
    if not all((ROOT / r["path"]).is_file() for r in shipped[:2]):
        pytest.skip("no shipped policies yet")
    rows = heldout_rows([shipped[1]], ROOT, 2, shipped=shipped)
    assert [r["start"] for r in rows] == ["region", "handover"]
    assert headline_rows(rows)[shipped[1]["path"]]["start"] == "handover"


def test_policies_evaluate_sweeps_the_masters_wind_without_held_out_rows(tmp_path, monkeypatch):
    """The hierarchy (a shipped master) appears in the wind sweep, one row per Beaufort level; its held-out
    success stays Table 2's, so heldout.csv gets no master row."""
    masters = [r for r in ROWS if r["policy"] == "master"][:1]
    if not masters:
        pytest.skip("no shipped master")
    from plmr_cli.main import main
    from reproductions.subpolicies import INDEX_FIELDS, csv_text, read_index

    folder, out = tmp_path / "policies", tmp_path / "sub"
    folder.mkdir()
    (folder / "index.csv").write_text(csv_text(INDEX_FIELDS, masters))
    monkeypatch.chdir(ROOT)
    assert main(["policies", "evaluate", "--dir", str(folder), "--out", str(out), "--episodes", "1",
                 "--sweep-episodes", "1"]) == 0
    sweep = read_index(out / "wind_sweep.csv")
    assert sorted(int(r["beaufort"]) for r in sweep) == [0, 1, 2, 3, 4, 5]
    assert {r["policy"] for r in sweep} == {"master"}
    assert read_index(out / "heldout.csv") == []
    size = (ROOT / masters[0]["path"]).stat().st_size  # the README states the checkpoints' total size
    assert f"The 1 checkpoint takes {size / 1e6:.1f} MB in all" in (folder / "README.md").read_text()
    other = "FDZ-5F" if masters[0]["damper"] == "FD-5" else "FD-5"  # a setting filter leaves the master out
    assert main(["policies", "evaluate", "--dir", str(folder), "--out", str(tmp_path / "none"), "--episodes", "1",
                 "--sweep-episodes", "1", "--damper", other]) == 0
    assert not (tmp_path / "none" / "wind_sweep.csv").exists()
    assert read_index(tmp_path / "none" / "heldout.csv") == []


def test_ship_candidates_offer_the_best_master_and_both_ddpg_actors(tmp_path):
    """Shipping picks on validation episodes among: a DDPG run's online and target actors (A25), a master's
    final and best-evaluated Q-networks (best.pt, when the run wrote one), or the one actor asked for."""
    from reproductions.subpolicies import ship_candidates

    (tmp_path / "agent.pt").write_bytes(b"")
    assert ship_candidates(tmp_path, "master") == {"online": (tmp_path / "agent.pt", "online")}
    (tmp_path / "best.pt").write_bytes(b"")
    assert ship_candidates(tmp_path, "master") == {"online": (tmp_path / "agent.pt", "online"),
                                                   "best": (tmp_path / "best.pt", "online")}
    assert ship_candidates(tmp_path, "tighten") == {"online": (tmp_path / "agent.pt", "online"),
                                                    "target": (tmp_path / "agent.pt", "target")}
    assert ship_candidates(tmp_path, "global", "target") == {"target": (tmp_path / "agent.pt", "target")}


def test_replace_rows_rewrites_only_the_rerun_setting(tmp_path):
    """The studies of results/subpolicies/ rerun one setting at a time: its rows are replaced, the others stay."""
    from reproductions.subpolicies import replace_rows

    out = tmp_path / "study.csv"
    replace_rows(out, [{"damper": "FD-5", "seed": 0, "success": 70.0}, {"damper": "FDZ-5F", "seed": 0, "success": 60.0}],
                 lambda r: True)
    replace_rows(out, [{"damper": "FD-5", "seed": 0, "success": 75.0}], lambda r: r["damper"] == "FD-5",
                 order=lambda r: r["damper"])
    assert out.read_text() == "damper,seed,success\nFD-5,0,75.0\nFDZ-5F,0,60.0\n"
    assert not list(tmp_path.glob("*.tmp*"))


def test_recheck_z_test_and_reserved_seeds():
    """The recheck's two-proportion z-test, and the episode seeds it refuses (those of actor choice, Table 2, held-out)."""
    from reproductions.recheck import overlaps_used, two_proportion_z

    assert two_proportion_z(50.0, 100, 50.0, 100) == 0.0
    assert two_proportion_z(0.0, 100, 0.0, 100) == 0.0 and two_proportion_z(100.0, 100, 100.0, 50) == 0.0
    assert two_proportion_z(80.0, 100, 60.0, 100) == pytest.approx(-3.086, abs=1e-3)
    assert two_proportion_z(60.0, 100, 80.0, 100) == pytest.approx(3.086, abs=1e-3)
    assert overlaps_used(3_000_000, 100) == 3_000_000 and overlaps_used(2_999_950, 100) == 3_000_000
    assert overlaps_used(1_099_999, 1) == 1_000_000 and overlaps_used(1_100_000, 100) is None
    assert overlaps_used(5_000_000, 100) is None


def test_policies_recheck_reevaluates_on_fresh_episodes(tmp_path, monkeypatch, capsys):
    """`plmr policies recheck`: an operation policy against its index.csv number, a master against its Table 2 row,
    on fresh episodes; a reserved --seed is a one-line error that writes nothing."""
    pick = [r for r in ROWS if (r["damper"], r["difficulty"], r["seed"]) == ("FD-5", "low", "0")
            and r["policy"] in ("global", "master")]
    if len(pick) < 2:
        pytest.skip("no shipped FD-5 low seed-0 global and master")
    from plmr_cli.main import main
    from reproductions.recheck import FIELDS
    from reproductions.subpolicies import INDEX_FIELDS, csv_text, read_index

    folder = tmp_path / "policies"
    folder.mkdir()
    (folder / "index.csv").write_text(csv_text(INDEX_FIELDS, pick))
    per_seed = tmp_path / "per_seed.csv"
    per_seed.write_text("damper,difficulty,architecture,training_seed,episodes,success_pct\n"
                        "FD-5,low,hierarchical,0,100,89.0\nFD-5,low,single-policy,0,100,0.0\n")
    monkeypatch.chdir(ROOT)
    out = tmp_path / "recheck.csv"
    args = ["policies", "recheck", "--dir", str(folder), "--table2", str(per_seed), "--out", str(out)]
    assert main([*args, "--seed", "3000050", "--episodes", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "3000050" in err and "3,000,000" in err
    assert not out.exists()
    assert main([*args, "--seed", "5000000", "--episodes", "2"]) == 0
    rows = read_index(out)
    assert tuple(rows[0]) == FIELDS and [r["policy"] for r in rows] == ["global", "master"]
    glob, master = rows
    assert glob["published_in"] == "index.csv" and glob["published_success"] == pick[0]["heldout_success"]
    assert master["published_in"] == "table2/per_seed.csv" and float(master["published_success"]) == 89.0
    assert {r["episodes"] for r in rows} == {"2"} and {r["within_sampling_error"] for r in rows} <= {"True", "False"}
    assert (tmp_path / "recheck.json").is_file()
    assert "of 2 shipped policies reproduce" in capsys.readouterr().out
    before = out.read_bytes()
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    bad_index = tmp_path / "gone"
    bad_index.mkdir()
    (bad_index / "index.csv").write_text(csv_text(INDEX_FIELDS, [{**pick[0], "path": "results/policies/nope.pt"}]))
    for extra, words in ((["--table2", str(tmp_path / "bad.csv")], "no column damper"),
                         (["--dir", str(bad_index)], "missing checkpoint")):
        assert main([*args, *extra, "--episodes", "1"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and words in err, err
    assert out.read_bytes() == before  # nothing half-written
    assert main(["policies", "evaluate", "--dir", str(bad_index), "--out", str(tmp_path / "ev"), "--episodes", "1",
                 "--sweep-episodes", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "missing checkpoint" in err and not (tmp_path / "ev").exists()
