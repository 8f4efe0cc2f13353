"""The scripts under experiments/: each answers --help, and every name it imports exists.

``--help`` runs as a subprocess (the scripts import the package only after parsing their arguments, so it is
quick); the import check reads each script's import statements and resolves them here, so a moved or renamed
package function breaks this test rather than the next experiment run. results/ holds no code.
"""
from __future__ import annotations

import ast
import importlib
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted((ROOT / "experiments").glob("*.py"))
OURS = ("agents", "sim2d", "reproductions", "plmr_cli")


def test_there_are_experiments_and_no_code_under_results():
    assert SCRIPTS
    assert sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "results").rglob("*.py")) == []


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_help(script: Path):
    out = subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True, timeout=30, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("usage: ") and f"experiments/{script.name}" in out.stdout


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.name)
def test_imports_resolve(script: Path):
    for node in ast.walk(ast.parse(script.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                assert importlib.util.find_spec(alias.name.split(".")[0]) is not None, alias.name
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module != "__future__":
            top = node.module.split(".")[0]
            if top not in OURS:  # third party: installed (not imported here, to stay quick)
                assert importlib.util.find_spec(top) is not None, node.module
                continue
            module = importlib.import_module(node.module)
            for alias in node.names:
                assert hasattr(module, alias.name) or importlib.util.find_spec(f"{node.module}.{alias.name}"), \
                    f"{script.name}: from {node.module} import {alias.name}"


def test_soak_smoke(tmp_path):
    """experiments/soak.py (make soak) on a few hundred steps per env: every count is there and 0."""
    import json

    out = tmp_path / "soak.json"
    done = subprocess.run([sys.executable, "-W", "ignore", str(ROOT / "experiments" / "soak.py"), "--steps", "300",
                           "--master-steps", "12", "--seed", "3", "--out", str(out)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    report = json.loads(out.read_text())
    assert set(report["envs"]) == {"global", "approach", "approach-bolt", "tighten", "tighten-bolt", "single", "master",
                                   "global-bolt", "single-bolt", "master-bolt"}
    for name, counts in report["envs"].items():
        assert counts["steps"] == (12 if name.startswith("master") else 300), name
        assert all(counts[k] == 0 for k in ("exceptions", "non_finite_obs", "obs_outside_space",
                                            "non_finite_rewards", "unrefused_invalid")), (name, counts)
    assert report["envs"]["master"]["refused"] > 0 and report["envs"]["master-bolt"]["refused"] > 0  # tried, refused
    from sim2d.interface import interface_kwargs

    for policy in ("global", "single", "master"):  # the -bolt entries soak the interface the shipped policies use
        assert report["envs"][f"{policy}-bolt"]["kwargs"] == interface_kwargs(policy, "bolt"), policy
    assert report["problems"] == 0
