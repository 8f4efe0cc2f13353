"""``plmr info``: versions, registered envs, damper models, difficulty levels, presets."""
from __future__ import annotations

import json

import typer

from plmr_cli.main import app


def collect_info() -> dict:
    import gymnasium as gym

    import sim2d
    from agents.io import git_commit, package_versions
    from sim2d.params import damper_models, difficulty_levels

    envs = {}
    for policy, env_id in sim2d.POLICY_ENV_IDS.items():
        spec = gym.spec(env_id)
        envs[env_id] = {"policy": policy, "max_episode_steps": spec.max_episode_steps}
    try:
        from reproductions.presets import available_presets  # type: ignore[attr-defined]

        presets = list(available_presets())
    except Exception:  # noqa: BLE001 - the reproductions package may not define presets yet
        presets = []
    return {
        "versions": package_versions(),
        "git_commit": git_commit(),
        "envs": envs,
        "dampers": {k: v.description for k, v in damper_models().items()},
        "difficulties": {k: v.description for k, v in difficulty_levels().items()},
        "presets": presets,
    }


@app.command("info")
def info(as_json: bool = typer.Option(False, "--json", help="Print one JSON object.")) -> None:
    """Versions, registered envs, damper models, difficulty levels and reproduction presets."""
    data = collect_info()
    if as_json:
        typer.echo(json.dumps(data, indent=2))
        return
    lines = ["plmr " + data["versions"].get("plmr", "?") + f"  (commit {data['git_commit']})", "", "versions:"]
    lines += [f"  {k:<13} {v}" for k, v in data["versions"].items()]
    lines += ["", "environments:"]
    lines += [f"  {k:<24} policy={v['policy']:<9} max_episode_steps={v['max_episode_steps']}" for k, v in data["envs"].items()]
    lines += ["", "damper models:"] + [f"  {k:<8} {v}" for k, v in data["dampers"].items()]
    lines += ["", "difficulty levels:"] + [f"  {k:<8} {v}" for k, v in data["difficulties"].items()]
    lines += ["", "presets: " + (", ".join(data["presets"]) or "(none)")]
    typer.echo("\n".join(lines))
