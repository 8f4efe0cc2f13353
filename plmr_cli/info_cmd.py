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
    presets = preset_descriptions()
    return {
        "versions": package_versions(),
        "git_commit": git_commit(),
        "envs": envs,
        "dampers": {k: v.description for k, v in damper_models().items()},
        "difficulties": {k: v.description for k, v in difficulty_levels().items()},
        "presets": list(presets),
        "preset_descriptions": presets,
    }


def preset_descriptions() -> dict[str, str]:
    """Name -> description of every shipped preset (reproductions/presets/*.toml).

    The names are :data:`reproductions.preset.PRESET_NAMES`, the files those :func:`~reproductions.preset.load_preset`
    reads; only their ``description`` is read here (tomllib), not the full validation, which imports
    the learners (torch) to check the hyperparameter tables: ``plmr info`` stays fast."""
    import tomllib
    from importlib import resources

    try:
        from reproductions.preset import PRESET_NAMES
    except ImportError as exc:
        return {"(unavailable)": f"reproductions.preset cannot be imported: {exc}"}
    out = {}
    for name in PRESET_NAMES:
        try:
            text = resources.files("reproductions").joinpath("presets", f"{name}.toml").read_text(encoding="utf-8")
            out[name] = str(tomllib.loads(text).get("description", ""))
        except (OSError, ValueError) as exc:
            out[name] = f"(unreadable: {type(exc).__name__})"
    return out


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
    lines += ["", "presets (plmr reproduce --preset NAME):"]
    width = max((len(k) for k in data["preset_descriptions"]), default=0)
    lines += [f"  {k:<{width}}  {v}" for k, v in data["preset_descriptions"].items()] or ["  (none)"]
    typer.echo("\n".join(lines))
