"""The Ray backend (reproductions.ray_backend, agents.ray_source): same CSVs as the local backend, one-line errors.

One local Ray instance (2 CPUs) serves the whole module. The smoke preset runs once per backend; the Ray run
treats every task as if it ran on another node (``PLMR_RAY_FORCE_REMOTE``), so every file reaches the cache
only as bytes returned through Ray and written by the driver.
"""
from __future__ import annotations

from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from plmr_cli.main import main  # noqa: E402
from reproductions.preset import load_preset  # noqa: E402
from reproductions.runner import reproduce  # noqa: E402


@pytest.mark.parametrize("argv, fragment", [
    (["--backend", "dask"], "dask"),
    (["--address", "auto"], "--backend ray"),
    (["--backend", "ray", "--address", "127.0.0.1:1"], "127.0.0.1:1"),
    (["--backend", "ray", "--address", "nohost"], "nohost"),
])
def test_bad_backend_options_give_one_line(argv, fragment, tmp_path, capsys):
    assert not ray.is_initialized()  # these run before the module's Ray starts: --address is really used
    code = main(["reproduce", "table2", "--preset", "smoke", "--out", str(tmp_path / "r"), "--quiet", *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and fragment in err and "Traceback" not in err


@pytest.fixture(scope="module")
def ray_session():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def both(ray_session, tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("backends")
    smoke = load_preset("smoke")
    reproduce("all", smoke, root / "local", quiet=True)
    mp = pytest.MonkeyPatch()
    mp.setenv("PLMR_RAY_FORCE_REMOTE", "1")
    try:
        reproduce("all", smoke, root / "ray", quiet=True, backend="ray")
    finally:
        mp.undo()
    return root / "local", root / "ray"


def _result_csvs(out: Path) -> list[str]:
    return sorted(str(p.relative_to(out)) for p in out.rglob("*.csv")
                  if "cache" not in p.relative_to(out).parts and p.name != "timings.csv")


def test_smoke_csvs_identical_on_both_backends(both):
    local, ray_out = both
    names = _result_csvs(local)
    assert names == _result_csvs(ray_out)
    for must in ("table2/table2.csv", "table2/per_seed.csv", "table2/episodes.csv", "fig5/trace.csv",
                 "fig4/a/ddqn/seed0.csv", "fig4/c/approach/seed0.csv"):
        assert must in names
    differ = [n for n in names if (local / n).read_bytes() != (ray_out / n).read_bytes()]
    assert differ == []


def test_ray_cache_holds_the_same_files(both):
    local, ray_out = both

    def files(out: Path) -> dict[str, int]:
        return {str(p.relative_to(out / "cache")): 1 for p in (out / "cache").rglob("*")
                if p.is_file() and "expert" not in p.parts}

    assert files(local) == files(ray_out)
    for kind in ("eval", "fig5"):
        for p in (local / "cache" / kind).glob("*.csv"):
            assert p.read_bytes() == (ray_out / "cache" / kind / p.name).read_bytes(), p.name


def test_resume_reruns_only_what_is_missing(both, capsys):
    _, ray_out = both
    train = sorted((ray_out / "cache" / "train").glob("tighten-*"))[0]
    import shutil

    shutil.rmtree(train)  # a training run the killed driver never received
    for p in (ray_out / "cache" / "eval").glob("single-*.csv"):
        p.unlink()  # and some evaluations
    before = {n: (ray_out / n).read_bytes() for n in _result_csvs(ray_out)}
    summary = reproduce("all", load_preset("smoke"), ray_out, resume=True, backend="ray")
    err = capsys.readouterr().err
    assert "train tighten" in err and (train / "summary.json").is_file()
    ran = [line for line in err.splitlines() if "/29]" in line and " s " in line and "cached" not in line]
    assert 1 <= len(ran) < 29, ran  # the deleted ones, not the finished ones
    assert summary["claims"]
    assert {n: (ray_out / n).read_bytes() for n in _result_csvs(ray_out)} == before


def test_cpu_need_is_the_apce_worker_count():
    from reproductions.jobs import Job
    from reproductions.ray_backend import cpu_need

    assert cpu_need(Job("k", "l", "train", "m:f", {"config": {"workers": 4}, "folder": "x"})) == 4
    assert cpu_need(Job("k", "l", "train", "m:f", {"config": {"workers": 1}, "folder": "x"})) == 1
    assert cpu_need(Job("k", "l", "eval", "m:f", {"out_csv": "x.csv"})) == 1


def test_release_is_the_dependency_scan_of_both_backends():
    from reproductions.jobs import Job, release

    jobs = [Job("a", "a", "train", "m:f", {}), Job("b", "b", "eval", "m:f", {}, deps=("a",)),
            Job("c", "c", "eval", "m:f", {}, deps=("x",)), Job("d", "d", "train", "m:f", {})]
    by_key = {j.key: j for j in jobs}
    pending, results, failed, started, finished = list(by_key), {}, {"x": "boom"}, [], []

    def finish(job, result, error=""):
        finished.append((job.key, error))

    # c's dep failed: finished with "needs x"; a starts; b waits for a; d waits for room (one slot)
    assert release(pending, by_key, results, failed, finish, lambda j: started.append(j.key),
                   can_start=lambda j: len(started) < 1)
    assert (started, finished, pending) == (["a"], [("c", "needs x")], ["b", "d"])
    results["a"] = {}
    assert release(pending, by_key, results, failed, finish, lambda j: started.append(j.key))
    assert (started, pending) == (["a", "b", "d"], [])
    assert not release(pending, by_key, results, failed, finish, lambda j: started.append(j.key))


def test_without_ray_the_backend_says_how_to_install(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(__import__("sys").modules, "ray", None)  # `import ray` raises ImportError
    code = main(["reproduce", "all", "--preset", "smoke", "--out", str(tmp_path / "r"), "--backend", "ray"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and "pip install 'plmr[ray]'" in err and "Traceback" not in err


# --------------------------------------------------------------------------------------------------
# plmr train --backend ray: the APCE workers as Ray actors (agents.ray_source)
# --------------------------------------------------------------------------------------------------
def test_train_workers_as_ray_actors_and_resume(ray_session, tmp_path, capsys):
    import json

    import torch

    cfg = tmp_path / "tiny.toml"
    cfg.write_text("eval_every = 0\neval_episodes = 1\nchunk_size = 16\n[ddpg]\nlearning_starts = 64\nbatch_size = 32\n")
    out = tmp_path / "run"
    base = ["train", "--config", str(cfg), "--policy", "approach", "--workers", "2", "--backend", "ray",
            "--out", str(out), "-q"]
    # the actors run asynchronously (APCE): the budget is long enough for the later-starting one to deliver too
    # (with 300 steps and a faster env one actor once delivered them all before the other's first chunk)
    assert main([*base, "--steps", "1500"]) == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["workers"], summary["env_steps"]) == (2, 1500) and summary["updates"] > 0
    source = torch.load(out / "resume.pt", map_location="cpu", weights_only=False)["source"]
    assert source["kind"] == "ray" and all(n > 0 for n in source["worker_steps"])  # both actors delivered
    assert main([*base, "--steps", "1600", "--resume"]) == 0, capsys.readouterr().err
    assert json.loads((out / "summary.json").read_text())["env_steps"] == 1600


def test_train_backend_errors_are_one_line(monkeypatch, tmp_path, capsys):
    code = main(["train", "--policy", "approach", "--steps", "10", "--address", "auto", "--out", str(tmp_path / "a")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "--backend ray" in err
    monkeypatch.setitem(__import__("sys").modules, "ray", None)
    code = main(["train", "--policy", "approach", "--steps", "10", "--workers", "2", "--backend", "ray",
                 "--out", str(tmp_path / "b")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "pip install 'plmr[ray]'" in err
    assert not (tmp_path / "b").exists()


def test_both_backends_start_the_longest_critical_path_first():
    """A long independent job (the single policies' training) goes before the first link of a shorter chain; a
    cached job counts nothing; ties keep the plan order."""
    from reproductions.jobs import Job, critical_path_order

    jobs = [Job("global", "g", "train", "m:f", {}, cost=10.0),
            Job("master", "m", "train", "m:f", {}, deps=("global",), cost=10.0),
            Job("eval", "e", "eval", "m:f", {}, deps=("master",), cost=1.0),
            Job("cached", "c", "train", "m:f", {}, cost=100.0, ready=True),
            Job("single", "s", "train", "m:f", {}, cost=30.0),
            Job("trace", "t", "trace", "m:f", {}, cost=1.0)]
    assert critical_path_order(jobs) == ["single", "global", "master", "eval", "trace", "cached"]
