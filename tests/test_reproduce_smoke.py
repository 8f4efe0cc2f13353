"""`plmr reproduce all --preset smoke`: every artefact exists with the right columns; plots redraw from CSVs.

The whole smoke pipeline (training every policy on tiny budgets, Table 2 evaluations, Fig. 5 traces,
figures, claims) runs once per test session into a temporary folder, through the CLI entry point.
"""
from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import pytest

from plmr_cli.main import main

FIG4_COLUMNS = ["episode", "env_steps", "return", "seed", "success"]


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reproduce") / "results"
    assert main(["reproduce", "all", "--preset", "smoke", "--out", str(out), "--quiet"]) == 0
    return out


def _header(path: Path) -> list[str]:
    with open(path, newline="") as fh:
        return next(csv.reader(fh))


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_fig4_raw_csvs(smoke):
    for panel, methods in {"a": ("ddqn", "dqn"), "b": ("imitation", "ddpg"), "c": ("approach", "tighten")}.items():
        for method in methods:
            folder = smoke / "fig4" / panel / method
            if (folder / "UNAVAILABLE.txt").is_file():  # the imitation arm, until agents.imitation exists
                assert method == "imitation"
                assert "not run" in (folder / "UNAVAILABLE.txt").read_text()
                continue
            files = sorted(folder.glob("seed*.csv"))
            assert files, folder
            for f in files:
                assert _header(f) == FIG4_COLUMNS
                assert _rows(f), f
    for name in ("fig4.png", "fig4.svg", "manifest.json", "fig4b_eval.png"):
        assert (smoke / "fig4" / name).is_file()
    from reproductions.fig4 import EVAL_FIELDS

    evals = smoke / "fig4" / "b" / "ddpg" / "eval_seed0.csv"  # noise-free evaluations, step 0 first
    assert _header(evals) == list(EVAL_FIELDS)
    assert [int(r["env_steps"]) for r in _rows(evals)][:2] == [0, 100]


def test_fig5_trace_three_winds(smoke):
    from reproductions.fig5 import OUTCOME_FIELDS, TRACE_FIELDS

    trace = smoke / "fig5" / "trace.csv"
    assert _header(trace) == list(TRACE_FIELDS)
    rows = _rows(trace)
    assert {r["beaufort"] for r in rows if r["agent"] == "hierarchical"} >= {"0", "2", "3"}
    assert {r["active_policy"] for r in rows} <= {"", "global", "approach", "tighten"}
    assert _header(smoke / "fig5" / "outcomes.csv") == list(OUTCOME_FIELDS)
    for name in ("fig5.png", "fig5.svg", "manifest.json"):
        assert (smoke / "fig5" / name).is_file()


def test_table2_columns_and_rows(smoke):
    from reproductions.table2 import EPISODE_FIELDS, PER_SEED_FIELDS, TABLE_FIELDS

    folder = smoke / "table2"
    assert _header(folder / "table2.csv") == list(TABLE_FIELDS)
    assert _header(folder / "per_seed.csv") == list(PER_SEED_FIELDS)
    assert _header(folder / "episodes.csv") == list(EPISODE_FIELDS)
    rows = _rows(folder / "table2.csv")
    got = {(r["damper"], r["difficulty"], r["architecture"]) for r in rows}
    want = {(d, diff, a) for d in ("FD-5", "FDZ-5F") for diff in ("low", "high") for a in ("hierarchical", "single-policy")}
    assert want <= got
    md = (folder / "table2.md").read_text()
    assert "paper (reference)" in md and "(ours)" in md
    for name in ("table2.png", "table2.svg", "manifest.json", "table2_paper_reference.csv"):
        assert (folder / name).is_file()


def test_manifests_claims_timings(smoke):
    for art in ("fig4", "fig5", "table2"):
        m = json.loads((smoke / art / "manifest.json").read_text())
        for key in ("config", "seeds", "versions", "git_commit", "stages", "wall_clock_s", "budgets"):
            assert key in m, (art, key)
        b = m["budgets"]  # single policy gets the hierarchy's total, master decisions x 10
        assert b["single_policy_env_steps"] == b["global"] + b["approach"] + b["tighten"] + 10 * b["master_decisions"]
    claims = (smoke / "claims.md").read_text()
    for cid in ("C1", "C2", "C3", "C4", "C5", "C6"):
        assert f"## {cid} — " in claims
    verdicts = {r["claim"]: r["verdict"] for r in _rows(smoke / "claims.csv")}
    assert set(verdicts) == {"C1", "C2", "C3", "C4", "C5", "C6"}
    assert set(verdicts.values()) <= {"reproduced", "not reproduced", "inconclusive"}
    assert (smoke / "timings.csv").is_file() and "paper" in (smoke / "timings.md").read_text()


def test_plot_redraws_from_csv_alone(smoke, tmp_path):
    """Copy only the Table 2 CSVs elsewhere and redraw the figure from them."""
    from reproductions import plots

    for name in ("table2.csv", "table2_paper_reference.csv"):
        (tmp_path / name).write_bytes((smoke / "table2" / name).read_bytes())
    written = plots.redraw("table2", tmp_path)
    assert [p.name for p in written] == ["table2.png", "table2.svg"]
    assert all(p.stat().st_size > 1000 for p in written)
    # Fig. 4 from its raw per-seed CSVs only (no trainer folders, no manifest)
    dst = tmp_path / "fig4"
    for f in (smoke / "fig4").rglob("*"):
        if f.is_file() and f.suffix in (".csv", ".txt"):
            target = dst / f.relative_to(smoke / "fig4")
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(f.read_bytes())
    assert [p.name for p in plots.redraw("fig4", dst)] == ["fig4.png", "fig4.svg", "fig4b_eval.png", "fig4b_eval.svg"]


def test_resume_reuses_cache_and_skips_written_artefacts(smoke, capsys):
    assert main(["reproduce", "table2", "--preset", "smoke", "--out", str(smoke), "--resume"]) == 0
    err = capsys.readouterr().err
    jobs, cached = re.search(r"(\d+) jobs \(\d+ training runs, (\d+) already cached\)", err).groups()
    assert jobs == cached and "up to date (resume)" in err


@pytest.mark.parametrize("argv, needle", [
    (["reproduce", "fig6", "--preset", "smoke"], "fig6"),
    (["reproduce", "all", "--preset", "huge"], "huge"),
    (["reproduce", "all", "--preset", "smoke", "--seeds", "0"], "--seeds"),
])
def test_bad_values_one_line_exit_2(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err


def test_table2_from_shipped_policies_without_training(smoke, tmp_path, monkeypatch):
    """`plmr policies ship` the smoke run's FD-5 hierarchy and single policy (paths relative to the folder the
    commands run in), then `plmr reproduce table2 --policies` evaluates them without training anything."""
    cache = smoke / "cache" / "train"
    runs = {}
    for folder in cache.iterdir():
        cfg = json.loads((folder / "config.json").read_text())
        if cfg["damper"] == "FD-5" and cfg.get("algo") != "dqn":
            runs[cfg["policy"]] = folder
    monkeypatch.chdir(tmp_path)
    for name in ("global", "approach", "tighten", "single"):
        assert main(["policies", "ship", str(runs[name]), "--policy", name, "--damper", "FD-5", "--difficulty", "high",
                     "--seed", "0", "--to", "pol"]) == 0
    subs = [f"--sub-policy={n}=pol/{n}/FD-5-high-s0.pt" for n in ("global", "approach", "tighten")]
    assert main(["policies", "ship", str(runs["master"]), "--policy", "master", "--damper", "FD-5", "--difficulty",
                 "high", "--seed", "0", "--to", "pol", *subs]) == 0
    index = _rows(tmp_path / "pol" / "index.csv")
    assert {r["policy"] for r in index} == {"global", "approach", "tighten", "single", "master"}
    assert all(not Path(r["path"]).is_absolute() for r in index)
    readme = (tmp_path / "pol" / "README.md").read_text()  # rewritten by every ship
    assert "`plmr policies ship`" in readme and "| master | FD-5 | high | 0 |" in readme
    assert main(["reproduce", "table2", "--preset", "smoke", "--policies", "pol", "--out", "res", "--quiet"]) == 0
    rows = _rows(tmp_path / "res" / "table2" / "table2.csv")
    assert {(r["damper"], r["difficulty"], r["architecture"]) for r in rows} >= {
        ("FD-5", "low", "hierarchical"), ("FD-5", "high", "single-policy")}
    assert not list((tmp_path / "res").glob("cache/train/*"))  # nothing was trained
    manifest = json.loads((tmp_path / "res" / "table2" / "manifest.json").read_text())
    assert any("no shipped master" in n for n in manifest["notes"])
    timings = (tmp_path / "res" / "timings.md").read_text()
    assert "shipped policies' own runs" in timings and "| approach steps |" in timings  # rates for the estimate
    assert (tmp_path / "pol" / "curves" / "c" / "approach" / "FD-5-high-s0.csv").is_file()  # shipped with the policy
    assert main(["reproduce", "fig4", "--preset", "smoke", "--policies", "pol", "--out", "res2", "--quiet"]) == 0
    assert _header(tmp_path / "res2" / "fig4" / "c" / "tighten" / "seed0.csv") == FIG4_COLUMNS
    assert (tmp_path / "res2" / "fig4" / "a" / "dqn" / "UNAVAILABLE.txt").is_file()  # its curve was not shipped


def test_shipped_train_rates_count_a_seed_batch_once():
    """Three seeds batched in one process share its wall-clock (each records it at its own finish, a fraction of a
    second apart); a solo run has its own."""
    from reproductions.shipped import train_rates

    row = {"policy": "approach", "damper": "FD-5", "difficulty": "high", "train_env_steps": "1000", "train_wall_s": "30"}
    index = [{**row, "seed": str(s), "train_wall_s": wall} for s, wall in enumerate(("30", "30.1", "30.05"))]
    index.append({**row, "difficulty": "low", "seed": "0", "train_wall_s": "20"})
    index.append({"policy": "master", "damper": "FD-5", "difficulty": "low", "seed": "0", "train_env_steps": "500",
                  "train_wall_s": "100"})
    index.append({"policy": "global", "damper": "FD-5", "difficulty": "low", "seed": "0", "train_env_steps": "",
                  "train_wall_s": ""})  # no record: no rate
    rates = train_rates(index)
    assert rates == {"approach steps": (30 + 20) / 4000, "master decisions": 100 / 500}


def test_a_preset_trains_its_seeds_batched_with_the_numbers_of_seed_by_seed(tmp_path):
    """Issue 17: the runner trains the seeds of a policy in one seed batch where it can (every policy of the smoke
    preset: no ensemble, no expert data), and Table 2's per-episode rows are those of the seeds trained one by one."""
    from reproductions.planning import Request, make_plan
    from reproductions.preset import load_preset
    from reproductions.runner import reproduce

    preset = load_preset("smoke").with_overrides(seeds=2, first_seed=3, dampers=["FD-5"], difficulties=["low"])
    solo = preset.model_copy(update={"train": preset.train.model_copy(update={"seed_batch": False})})
    planned = make_plan(Request(("table2",), preset, tmp_path / "x", tmp_path / "x" / "cache", dry_run=True))
    batches = [j for j in planned.jobs if j.is_batch]
    assert len(batches) == 5 and all(len(j.kwargs["folders"]) == 2 for j in batches)  # global, approach, tighten,
    assert all(j.batch for j in planned.jobs if j.stage == "train" and j not in batches)  # master, single
    rows = {}
    for name, p in (("batched", preset), ("solo", solo)):
        assert reproduce("table2", p, tmp_path / name, quiet=True)["wall_s"] > 0
        rows[name] = [{k: v for k, v in r.items() if "wall" not in k}
                      for r in _rows(tmp_path / name / "table2" / "episodes.csv")]
    assert rows["batched"] == rows["solo"] and {r["training_seed"] for r in rows["solo"]} == {"3", "4"}
    timings = _rows(tmp_path / "batched" / "timings.csv")
    assert any(r["job"].startswith("train approach FD-5/high seeds 3, 4") for r in timings)
