"""Training recipes: run configs (``<name>.toml``, read by :func:`agents.run_config.make_config`) that a
preset's ``[train] recipes`` table names per policy, and that ``plmr train --config`` runs on their own. A
recipe may start from another (``extends = "other.toml"``) and say only what differs."""
from __future__ import annotations

from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any


@cache
def recipe_names() -> tuple[str, ...]:
    """The recipes shipped with the package."""
    return tuple(sorted(f.name[:-5] for f in resources.files(__name__).iterdir() if f.name.endswith(".toml")))


def load_recipe(name: str) -> dict[str, Any]:
    """The run-config table of recipe ``name`` (ValueError naming the allowed ones)."""
    if name not in recipe_names():
        raise ValueError(f"recipe {name!r}: allowed {', '.join(recipe_names())}")
    from agents.run_config import read_config_file

    return read_config_file(Path(str(resources.files(__name__).joinpath(f"{name}.toml"))))
