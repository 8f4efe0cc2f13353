"""``plmr scripted``: evaluate the scripted reference controller (the task without learning)."""
from __future__ import annotations

import json
import typer

from plmr_cli.main import app
from plmr_cli.common import DamperName as Damper
from plmr_cli.common import DifficultyName as Difficulty
from plmr_cli.common import PolicyName as ScriptedTask
from plmr_cli.common import strict_json
from plmr_cli.errors import Interrupted, Stopped


@app.command("scripted")
def scripted(
    policy: ScriptedTask = typer.Option(ScriptedTask.single, "--policy", help="Task: a sub-task, the full task (single) or the master env."),
    damper: Damper = typer.Option(Damper.fd5, "--damper", help="Damper model."),
    difficulty: Difficulty = typer.Option(Difficulty.low, "--difficulty", help="Difficulty level."),
    episodes: int = typer.Option(100, "--episodes", min=1, max=100_000, help="Seeded episodes."),
    seed: int = typer.Option(0, "--seed", min=0, help="Episode i is reset with seed + i."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object (aggregates and rows)."),
) -> None:
    """Success, collision, path length and completion time of the scripted reference controller."""
    import sim2d
    from agents.evaluate import evaluate_policy
    from sim2d.scripted import ScriptedController, ScriptedMaster

    env = sim2d.make_env(policy.value, damper=damper.value, difficulty=difficulty.value)
    ctrl = ScriptedMaster(env) if policy is ScriptedTask.master else ScriptedController(env)
    try:
        result = evaluate_policy(ctrl, lambda: env, episodes, seed)
    except Stopped as exc:
        raise Interrupted(f"{exc.name} during the scripted evaluation: nothing to save (plmr scripted writes no "
                          "files; seeded episodes, so running it again gives the same result)", exc.signum) from None
    result = {"controller": "scripted", "policy": policy.value, "damper": damper.value,
              "difficulty": difficulty.value, **result}
    if as_json:
        typer.echo(json.dumps(strict_json(result)))
        return
    typer.echo(
        f"scripted controller, {policy.value} on {damper.value}/{difficulty.value}, seeds {seed}..{seed + episodes - 1}: "
        f"success {100 * result['success_rate']:.1f}%, collision {100 * result['collision_rate']:.1f}%, "
        f"path {result['path_length_mean']:.2f} ± {result['path_length_std']:.2f} m, "
        f"time {result['completion_time_mean']:.1f} ± {result['completion_time_std']:.1f} s "
        f"({result['wall_time_s']:.0f} s wall)"
    )
