"""Curve and table of the bolt-frame local-approach runs (issue #3's learning check), from their files.

    python experiments/bolt_frame_report.py [--dir results/learning/bolt_frame]

reads ``seed*/eval.csv`` (the periodic evaluations: 20 deterministic episodes from the stand-off, seeds
1,000,000 + i), ``seed*/summary.json`` and ``seed*/heldout_{final,best,target}.json`` (``plmr evaluate
--episodes 100 --seed 2000000 --json`` of agent.pt, of best.pt and of agent.pt with ``--actor target``;
episode rows dropped), and writes ``curve.png`` and ``results.md`` beside them. Nothing is typed in by hand.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd

RUNS = Path(__file__).resolve().parents[1] / "results" / "learning" / "bolt_frame"
TARGET = 0.8
#: held-out evaluations (100 episodes from seed 2,000,000): file suffix -> column title
HELDOUT = {"final": "agent.pt", "best": "best.pt (its step)", "target": "agent.pt, target actor (A25)"}


def load(folder: Path) -> dict:
    import pandas as pd

    seed = int(folder.name.removeprefix("seed"))
    held = {k: json.loads((folder / f"heldout_{k}.json").read_text()) for k in HELDOUT
            if (folder / f"heldout_{k}.json").exists()}
    return {"seed": seed, "eval": pd.read_csv(folder / "eval.csv"),
            "summary": json.loads((folder / "summary.json").read_text()), "heldout": held}


def first_at_target(ev: pd.DataFrame) -> pd.Series | None:
    hit = ev[ev.success_rate >= TARGET]
    return None if hit.empty else hit.iloc[0]


def pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def table(runs: list[dict]) -> str:
    heads = " | ".join(f"{title}: success / collision" for title in HELDOUT.values())
    lines = [f"| seed | first evaluation ≥ 80 %: env steps (wall-clock) | evaluations ≥ 80 % from then on | "
             f"last evaluation | {heads} | run wall-clock |", "|---" * (5 + len(HELDOUT)) + "|"]
    for r in runs:
        ev, s = r["eval"], r["summary"]
        hit = first_at_target(ev)
        if hit is None:
            first, later = "never", "–"
        else:
            after = ev[ev.env_steps >= hit.env_steps]
            first = f"{int(hit.env_steps):,} ({hit.wall_time_s / 60:.1f} min)"
            later = f"{int((after.success_rate >= TARGET).sum())} of {len(after)}"
        cells = []
        for kind in HELDOUT:
            h = r["heldout"].get(kind)
            step = f" ({h['env_steps']:,})" if h and kind == "best" else ""
            cells.append("–" if h is None else f"{pct(h['success_rate'])} / {pct(h['collision_rate'])}{step}")
        lines.append(f"| {r['seed']} | {first} | {later} | {pct(ev.iloc[-1].success_rate)} | {' | '.join(cells)} | "
                     f"{s['wall_time_s'] / 60:.1f} min |")
    means = []
    for kind in HELDOUT:
        rates = [r["heldout"][kind] for r in runs if kind in r["heldout"]]
        means.append(f"{pct(sum(h['success_rate'] for h in rates) / len(rates))} / "
                     f"{pct(sum(h['collision_rate'] for h in rates) / len(rates))}" if rates else "–")
    lines.append(f"| mean | | | | {' | '.join(means)} | |")
    return "\n".join(lines)


def plot(runs: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for r in runs:
        ev = r["eval"]
        ax.plot(ev.env_steps / 1000, 100 * ev.success_rate, marker="o", ms=3, label=f"seed {r['seed']}")
    ax.axhline(100 * TARGET, color="grey", ls="--", lw=1, label="issue #3 target (80 %)")
    ax.set_xlabel("env steps (thousands)")
    ax.set_ylabel("evaluation success (%)")
    ax.set_ylim(-3, 103)
    ax.set_title("DDPG, local approach FD-5 low, bolt frame (A22–A24)", fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dir", type=Path, default=RUNS, help="folder of the seed*/ runs; curve.png and results.md go "
                                                           "there (default: %(default)s)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    import pandas as pd

    here: Path = parse_args(argv).dir
    runs = [load(d) for d in sorted(here.glob("seed*")) if (d / "eval.csv").exists()]
    if not runs:
        raise SystemExit(f"no seed*/eval.csv under {here}")
    plot(runs, here / "curve.png")
    text = ["# Bolt-frame local approach: results (written by experiments/bolt_frame_report.py)", "", table(runs), "",
            "Evaluation success per checkpoint (20 episodes each):", ""]
    wide = pd.concat([r["eval"].set_index("env_steps").success_rate.rename(f"seed {r['seed']}") for r in runs], axis=1)
    text += ["| env steps | " + " | ".join(wide.columns) + " |", "|---" * (len(wide.columns) + 1) + "|"]
    text += [f"| {int(step):,} | " + " | ".join("–" if v != v else pct(v) for v in row) + " |"
             for step, row in wide.iterrows()]
    (here / "results.md").write_text("\n".join(text) + "\n")
    print("\n".join(text))


if __name__ == "__main__":
    main()
