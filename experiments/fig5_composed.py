"""Fig. 5 and claim C4 for a composed hierarchy of four checkpoints (results/hierarchy_with_demos).

The same protocol as ``plmr reproduce``'s Fig. 5 (reproductions.fig5, the presets' defaults): FD-5 low, one
target task (the first seed >= 5,000,000 whose start agrees under every wind), Beaufort 0, 2 and 3, wind
from +x; the learned hierarchy beside the scripted reference. Writes trace.csv, outcomes.csv, fig5.png/svg
and claim_c4.md into OUT_DIR.

    python experiments/fig5_composed.py MASTER.pt GLOBAL.pt APPROACH.pt TIGHTEN.pt OUT_DIR
"""
from __future__ import annotations

import argparse
from pathlib import Path

LEVELS, ANGLE, SEED0 = [0, 2, 3], 0.0, 5_000_000


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for name in ("master", "global", "approach", "tighten"):
        p.add_argument(name, help=f"checkpoint (agent.pt) of the {name} policy")
    p.add_argument("out_dir", type=Path, help="folder for the traces, the figure and claim_c4.md")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    # Package imports after the arguments, so --help answers without loading torch.
    from agents.io import atomic_write_text
    from reproductions import fig5, plots
    from reproductions.claims import claim_c4

    out: Path = args.out_dir
    out.mkdir(parents=True, exist_ok=True)
    seed = fig5.common_task_seed("FD-5", "low", LEVELS, ANGLE, SEED0)
    paths = {"master": args.master, "global": getattr(args, "global"), "approach": args.approach,
             "tighten": args.tighten}
    csvs = []
    for agent in ("hierarchical", "scripted reference"):
        for level in LEVELS:
            csv = out / "traces" / f"{agent.replace(' ', '_')}_b{level}.csv"
            csv.parent.mkdir(exist_ok=True)
            fig5.trace_job(agent, "FD-5", "low", level, ANGLE, seed, paths, str(csv))
            csvs.append(csv)
    fig5.write_fig5(out, csvs)
    plots.save(plots.plot_fig5(out / "trace.csv", f"Fig. 5 (ours, composed hierarchy of results/hierarchy_with_demos, "
                               f"seed 0): FD-5 low, task seed {seed}"), out / "fig5")
    c = claim_c4(out)
    lines = ["# C4 for the composed hierarchy (seed 0)", "", f"**{c.verdict}**", "", f"*Rule.* {c.rule}", ""]
    lines += [f"- {n}" for n in c.numbers] + (["", f"*Likely cause.* {c.cause}"] if c.cause else [])
    atomic_write_text(out / "claim_c4.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
