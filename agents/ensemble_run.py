"""A training run of an ensemble (``ensemble = K`` in the run config, departure A35): K member runs, then one
ensemble checkpoint.

Member j is the same config at seed ``seed + j * ensemble_seed_stride`` (with ``ensemble = 1``), trained
by the ordinary :class:`~agents.trainer.Trainer` into ``out_dir/members/s<seed>/``, one after another; a
finished member is kept, so an interrupted ensemble run continues with ``--resume`` from where it stopped.
Then ``out_dir/agent.pt`` is the members' :func:`~agents.ensemble.export_ensemble` (each member's online
actor, as a trainer's ``agent.pt`` acts), so everything that reads a run's ``agent.pt`` (``plmr evaluate``,
a master's sub-policy, ``plmr reproduce``) runs the ensemble. ``summary.json`` adds the members' budgets.
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from agents.io import atomic_write_json, atomic_write_text, finite_or_none, manifest
from agents.run_config import TrainConfig, config_to_toml

MEMBERS_DIR = "members"


def member_configs(config: TrainConfig) -> list[TrainConfig]:
    """The members' run configs: ``config`` with ``ensemble = 1`` at its member seeds."""
    return [config.model_copy(update={"ensemble": 1, "seed": config.seed + j * config.ensemble_seed_stride})
            for j in range(config.ensemble)]


class EnsembleTrainer:
    """Trains an ensemble run (see the module doc); ``run()`` returns its summary, like a Trainer's."""

    def __init__(self, config: TrainConfig, out_dir: str | Path, *, resume: bool = False, quiet: bool = False,
                 progress: bool | None = None) -> None:
        if config.ensemble < 2:
            raise ValueError(f"an ensemble run needs ensemble >= 2, got {config.ensemble}")
        self.config = config
        self.out_dir = Path(out_dir)
        self.resume = resume
        self.quiet = quiet
        self.progress = progress
        self.members = member_configs(config)

    def member_dir(self, member: TrainConfig) -> Path:
        return self.out_dir / MEMBERS_DIR / f"s{member.seed}"

    def run(self) -> dict[str, Any]:
        from agents.ensemble import export_ensemble
        from agents.trainer import AGENT_FILE, build_trainer

        t0 = time.perf_counter()
        self.out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.out_dir / "config.toml", config_to_toml(self.config))
        atomic_write_json(self.out_dir / "config.json", self.config.model_dump(mode="json"))
        summaries = []
        for j, member in enumerate(self.members):
            folder = self.member_dir(member)
            if not (folder / "summary.json").is_file():
                if not self.quiet:
                    print(f"ensemble member {j + 1}/{len(self.members)}: seed {member.seed} -> {folder}", flush=True)
                again = self.resume and (folder / "resume.pt").is_file()
                build_trainer(member, folder, resume=again, quiet=self.quiet, progress=self.progress).run()
            summaries.append(json.loads((folder / "summary.json").read_text()))
        agent = export_ensemble([self.member_dir(m) / AGENT_FILE for m in self.members], self.out_dir / AGENT_FILE,
                                seed=self.config.seed)
        wall = sum(float(s["wall_time_s"]) for s in summaries)
        env_steps = sum(int(s["env_steps"]) for s in summaries)
        summary = {
            "out_dir": str(self.out_dir), "env_id": summaries[0]["env_id"], "policy": self.config.policy,
            "algo": self.config.algo, "ensemble": self.config.ensemble,
            "member_seeds": [m.seed for m in self.members], "workers": self.config.workers, "seed": self.config.seed,
            "env_steps": env_steps,
            "episodes": sum(int(s["episodes"]) for s in summaries),
            "updates": sum(int(s["updates"]) for s in summaries),
            "wall_time_s": wall, "steps_per_s": env_steps / wall if wall else None,
            "last_eval": None, "member_last_evals": [s.get("last_eval") for s in summaries],
            "agent_checkpoint": str(agent), "best_checkpoint": None, "best_eval_return": None,
            "this_call_wall_s": time.perf_counter() - t0,
        }
        atomic_write_json(self.out_dir / "summary.json", finite_or_none(summary))
        atomic_write_json(self.out_dir / "manifest.json", manifest(
            self.config, seeds=summary["member_seeds"], kind="train-ensemble", env_id=summary["env_id"],
            resumed=self.resume, wall_time_s=wall, env_steps=summary["env_steps"]))
        return summary
