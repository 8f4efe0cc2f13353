"""Fig. 5 and claim C4 for the composed hierarchy of this folder (not part of the package).

    python fig5_composed.py MASTER.pt GLOBAL.pt APPROACH.pt TIGHTEN.pt OUT_DIR

The same protocol as ``plmr reproduce``'s Fig. 5 (reproductions.fig5, the presets' defaults): FD-5 low, one
target task (the first seed >= 5,000,000 whose start agrees under every wind), Beaufort 0, 2 and 3, wind
from +x; the learned hierarchy beside the scripted reference. Writes trace.csv, outcomes.csv, fig5.png/svg
and claim_c4.md into OUT_DIR.
"""
import sys
from pathlib import Path

from agents.io import atomic_write_text
from reproductions import fig5, plots
from reproductions.claims import claim_c4

master, glob, approach, tighten, out = sys.argv[1:6]
out = Path(out)
out.mkdir(parents=True, exist_ok=True)
levels, angle = [0, 2, 3], 0.0
seed = fig5.common_task_seed("FD-5", "low", levels, angle, 5_000_000)
paths = {"master": master, "global": glob, "approach": approach, "tighten": tighten}
csvs = []
for agent in ("hierarchical", "scripted reference"):
    for level in levels:
        csv = out / "traces" / f"{agent.replace(' ', '_')}_b{level}.csv"
        csv.parent.mkdir(exist_ok=True)
        fig5.trace_job(agent, "FD-5", "low", level, angle, seed, paths, str(csv))
        csvs.append(csv)
fig5.write_fig5(out, csvs)
plots.save(plots.plot_fig5(out / "trace.csv", f"Fig. 5 (ours, composed hierarchy of results/hierarchy_with_demos, "
                           f"seed 0): FD-5 low, task seed {seed}"), out / "fig5")
c = claim_c4(out)
lines = [f"# C4 for the composed hierarchy (seed 0)", "", f"**{c.verdict}**", "", f"*Rule.* {c.rule}", ""]
lines += [f"- {n}" for n in c.numbers] + ([f"", f"*Likely cause.* {c.cause}"] if c.cause else [])
atomic_write_text(out / "claim_c4.md", "\n".join(lines) + "\n")
print("\n".join(lines))
