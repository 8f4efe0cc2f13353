"""``plmr render``: run one episode and write a PNG of one frame and a GIF of the episode."""
from __future__ import annotations

import math
from pathlib import Path

import typer

from plmr_cli.common import DamperName, DifficultyName, PolicyName, check_file_writable, check_mpl_backend
from plmr_cli.errors import UserError, bad_value
from plmr_cli.main import app

DEFAULT_RATE_HZ = 10.0  #: snapshots per simulated second when the env does not say (its render_fps)


def _controller(spec: str, env: object, policy: PolicyName) -> object:
    """``scripted`` or a checkpoint path -> an object with ``predict(obs, deterministic)``."""
    if spec == "scripted":
        from sim2d.scripted import ScriptedController, ScriptedMaster

        return ScriptedMaster(env) if policy is PolicyName.master else ScriptedController(env)
    path = Path(spec)
    if not path.exists():
        raise bad_value("--controller", spec, "'scripted' or the path of an existing checkpoint")
    try:
        from agents.checkpoint import CheckpointError, load_policy
    except ImportError as exc:
        raise UserError(f"cannot load checkpoint {spec!r}: agents.checkpoint is not available ({exc})") from exc
    try:  # refuses a checkpoint of another policy or with other observation/action spaces
        return load_policy(path, expect_policy=policy.value, env=env)
    except (CheckpointError, OSError, ValueError, KeyError, RuntimeError) as exc:
        raise UserError(str(exc).splitlines()[0] if str(exc) else f"cannot load checkpoint {spec!r}") from exc


@app.command("render")
def render(
    policy: PolicyName = typer.Option(PolicyName.global_, help="Which env (sub-policy task) to run."),
    damper: DamperName = typer.Option(DamperName.fd5, help="Damper model."),
    difficulty: DifficultyName = typer.Option(DifficultyName.low, help="Difficulty level."),
    wind: float | None = typer.Option(None, help="Mean wind speed in m/s (default: the env's own draw)."),
    seed: int = typer.Option(0, min=0, help="Seed of the episode (env reset)."),
    controller: str = typer.Option(
        "scripted", help="'scripted' or the path of a policy checkpoint (for master: its sub-policies are scripted)."
    ),
    png: Path = typer.Option(Path("results/sim/scene.png"), help="PNG of one frame."),
    gif: Path = typer.Option(Path("results/sim/episode.gif"), help="GIF of the episode."),
    frame: int = typer.Option(0, help="Which recorded frame goes in the PNG (negative counts from the end)."),
    max_steps: int = typer.Option(1000, min=1, max=100_000, help="Stop the episode after this many steps."),
    every: int = typer.Option(1, min=1, max=1000, help="Put every K-th frame in the GIF (plays in real time)."),
) -> None:
    """Run one episode with a controller and draw it (matplotlib, no display needed)."""
    if wind is not None and not (math.isfinite(wind) and wind >= 0.0):
        raise bad_value("--wind", wind, "a finite speed >= 0 m/s")
    check_mpl_backend()
    check_file_writable(png, "--png")  # both before the episode: a bad --gif must not leave a new PNG behind
    check_file_writable(gif, "--gif")
    try:
        import sim2d
        from sim2d.render import record_episode, save_gif, save_png

        make_env = sim2d.make_env
    except (ImportError, AttributeError) as exc:
        raise UserError(f"the simulator is not available: {exc}") from exc
    try:
        env = make_env(policy.value, damper=damper.value, difficulty=difficulty.value, wind=wind)
    except ValueError as exc:
        raise UserError(str(exc).splitlines()[0]) from exc
    try:
        snaps = record_episode(env, _controller(controller, env, policy), seed=seed, max_steps=max_steps)
        rate = float(env.metadata.get("render_fps", DEFAULT_RATE_HZ))  # master: one step per second
    finally:
        env.close()
    if not -len(snaps) <= frame < len(snaps):
        raise bad_value("--frame", frame, f"-{len(snaps)}..{len(snaps) - 1} (the episode has {len(snaps)} frames)")
    try:
        save_png(snaps[frame], png)
        save_gif(snaps, gif, fps=rate / every, every=every)
    except OSError as exc:
        raise UserError(f"cannot write output: {exc}") from exc
    last = snaps[-1]
    outcome = "collision" if last.collided else f"bolt {100 * last.bolt_progress:.0f} %"
    typer.echo(f"episode: {len(snaps) - 1} steps, {last.time_s:.1f} s, {outcome}")
    typer.echo(f"wrote {png} (frame {frame}, t={snaps[frame].time_s:.1f} s)")
    typer.echo(f"wrote {gif} ({len(snaps[::every])} frames at {rate / every:g} fps, real time)")
