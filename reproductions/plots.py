"""Figures drawn from the artefact CSVs alone (no training, no simulator): Fig. 4, Fig. 5, Table 2.

Redraw any figure from a results folder::

    python -m reproductions.plots fig4 results/fig4      # -> results/fig4/fig4.png and .svg
    python -m reproductions.plots fig5 results/fig5
    python -m reproductions.plots table2 results/table2

Each ``plot_*`` function returns a matplotlib Figure; :func:`save` writes PNG and SVG atomically.
"""
from __future__ import annotations

import csv
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

POLICY_LEVEL = {"global": -1, "approach": 0, "tighten": 1}
JOINTS = (("q_base", "base"), ("q_shoulder", "shoulder"), ("q_elbow", "elbow"), ("q_wrist", "wrist"))
METHOD_LABEL = {"ddqn": "DDQN master", "dqn": "DQN master", "imitation": "imitation + DDPG", "ddpg": "DDPG (no imitation)",
                "approach": "local approach", "tighten": "local tightening"}
ARCH_COLOR = {"hierarchical": "tab:blue", "oracle master": "tab:cyan", "single-policy": "tab:orange",
              "scripted reference": "tab:gray"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig: Any, stem: Path) -> list[Path]:
    """``stem``.png (150 dpi) and ``stem``.svg, atomically; closes the figure."""
    from agents.io import atomic_save_figure

    out = [atomic_save_figure(fig, stem.with_suffix(".png"), dpi=150, bbox_inches="tight"),
           atomic_save_figure(fig, stem.with_suffix(".svg"), bbox_inches="tight")]
    _plt().close(fig)
    return out


# --------------------------------------------------------------------------------------------------
# Fig. 4
# --------------------------------------------------------------------------------------------------
def curve_stats(seeds: list[dict[str, list[float]]], smooth: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(episode, mean, low, high) of the smoothed return over seeds, up to the shortest seed's length."""
    from reproductions.stats import moving_average

    n = min(len(s["return"]) for s in seeds)
    if n == 0:
        return (np.zeros(0),) * 4  # type: ignore[return-value]
    curves = np.array([moving_average(np.asarray(s["return"][:n]), smooth) for s in seeds])
    ep = np.arange(1, n + 1)
    return ep, curves.mean(axis=0), curves.min(axis=0), curves.max(axis=0)


def plot_fig4(fig4_dir: str | Path, smooth: int = 20, title: str = "") -> Any:
    """Fig. 4 (a)(b)(c) from ``fig4/<panel>/<method>/seed<k>.csv``: mean over seeds, band = min–max."""
    from reproductions.fig4 import PANELS, read_curves

    plt = _plt()
    data = read_curves(Path(fig4_dir))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for ax, (panel, (ptitle, methods)) in zip(axes, PANELS.items()):
        notes = []
        for i, (method, _) in enumerate(methods):
            seeds = data[panel][method]
            color = f"C{i}"
            if isinstance(seeds, str):
                notes.append(f"{METHOD_LABEL[method]}: {seeds}")
                continue
            if not seeds:
                notes.append(f"{METHOD_LABEL[method]}: no data")
                continue
            ep, mean, lo, hi = curve_stats(seeds, smooth)
            ax.plot(ep, mean, color=color, lw=1.5, ls=("-", "--")[i % 2], label=f"{METHOD_LABEL[method]} ({len(seeds)} seeds)")
            if len(seeds) > 1:
                ax.fill_between(ep, lo, hi, color=color, alpha=0.2, lw=0)
        ax.set_title(ptitle)
        ax.set_xlabel("episode")
        ax.set_ylabel(f"episode return (moving average, {smooth} ep.)")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="lower right", fontsize=8)
        if notes:
            import textwrap

            ax.text(0.02, 0.98, "\n".join(textwrap.fill(n, 60) for n in notes), transform=ax.transAxes, va="top",
                    fontsize=7, color="darkred", bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "darkred"})
    fig.suptitle(title or "Fig. 4 (ours): training curves, mean over seeds, band = min–max over seeds")
    fig.tight_layout()
    return fig


def plot_fig4b_eval(fig4_dir: str | Path, title: str = "") -> Any | None:
    """Fig. 4b's deterministic evaluations (``fig4/b/<method>/eval_seed<k>.csv``) against env steps:
    return and success rate, mean over seeds, band = min–max; None if there are none."""
    from reproductions.fig4 import read_evals

    data = read_evals(Path(fig4_dir))
    if not data:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for i, (method, seeds) in enumerate(data.items()):
        n = min(len(sd["env_steps"]) for sd in seeds)
        x = np.asarray(seeds[0]["env_steps"][:n])
        for ax, key in zip(axes, ("return_mean", "success_rate")):
            ys = np.array([sd[key][:n] for sd in seeds])
            ax.plot(x, ys.mean(axis=0), color=f"C{i}", ls=("-", "--")[i % 2], marker="o", ms=3,
                    label=f"{METHOD_LABEL[method]} ({len(seeds)} seeds)")
            if len(seeds) > 1:
                ax.fill_between(x, ys.min(axis=0), ys.max(axis=0), color=f"C{i}", alpha=0.2, lw=0)
    for ax, label in zip(axes, ("evaluation return (mean over episodes)", "evaluation success rate")):
        ax.set_xlabel("env steps")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(title or "Fig. 4b (ours): noise-free evaluations of the global policy, mean over seeds, band = min–max")
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------------------------------
# Fig. 5
# --------------------------------------------------------------------------------------------------
def plot_fig5_tasks(tasks_csv: str | Path, title: str = "") -> Any:
    """Fig. 5's many-task panel from ``fig5/tasks.csv`` and the ``tasks_summary.csv`` beside it
    (:func:`reproductions.fig5.write_tasks`): (a) per wind, the share of tasks completed and of tasks completed
    in the order global > approach > tightening; (b) when approach and tightening start in those."""
    plt = _plt()
    with open(tasks_csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    with open(Path(tasks_csv).with_name("tasks_summary.csv"), newline="") as fh:
        summary = list(csv.DictReader(fh))
    levels = [int(r["beaufort"]) for r in summary]
    succ = [float(r["success_pct"]) for r in summary]
    order = [float(r["right_order_pct"]) for r in summary]
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(10, 3.8))
    starts = [[[float(t) for t in r["switch_times_s"].split(";")][1:] for r in rows if int(r["beaufort"]) == b
               and r["success"] in ("True", "1") and r["right_order"] in ("True", "1")] for b in levels]
    x = np.arange(len(levels))
    ax_a.bar(x - 0.2, succ, 0.4, label="task completed")
    ax_a.bar(x + 0.2, order, 0.4, label="completed in the order G > A > T")
    ax_a.set_xticks(x, [f"Beaufort {b}" for b in levels])
    ax_a.set_ylabel("share of tasks (%)")
    ax_a.set_ylim(0, 100)
    ax_a.legend(fontsize=8)
    for k, name in ((0, "approach starts"), (1, "tightening starts")):
        data = [[s[k] for s in st] or [np.nan] for st in starts]
        ax_b.boxplot(data, positions=x + (k - 0.5) * 0.35, widths=0.3, manage_ticks=False)
        ax_b.plot([], [], label=f"{name} (box {'left' if k == 0 else 'right'})")
    ax_b.set_xticks(x, [f"Beaufort {b}" for b in levels])
    ax_b.set_ylabel("time (s) in completed, ordered tasks")
    ax_b.legend(fontsize=8)
    fig.suptitle(title, fontsize=9)
    return fig


def plot_fig5(trace_csv: str | Path, title: str = "") -> Any:
    """Fig. 5 from ``fig5/trace.csv``: (a) active sub-policy vs time, (b) joint positions vs time, per wind."""
    from reproductions.fig5 import read_trace, wind_label

    plt = _plt()
    rows = read_trace(Path(trace_csv))
    agents = [a for a in ("hierarchical", "scripted reference") if any(r["agent"] == a for r in rows)]
    fig, axes = plt.subplots(1 + len(JOINTS), len(agents), figsize=(6.5 * len(agents), 11), sharex="col",
                             squeeze=False, gridspec_kw={"height_ratios": [1.3, 1, 1, 1, 1]})
    for col, agent in enumerate(agents):
        mine = [r for r in rows if r["agent"] == agent]
        levels = sorted({r["beaufort"] for r in mine})
        for k, level in enumerate(levels):
            rs = [r for r in mine if r["beaufort"] == level]
            t = np.array([r["time_s"] for r in rs])
            color = f"C{k}"
            act = [(r["time_s"], POLICY_LEVEL[r["active_policy"]]) for r in rs if r["active_policy"]]
            if act:
                ta, ya = np.array(act).T
                axes[0, col].step(ta, ya + 0.06 * (k - (len(levels) - 1) / 2), where="pre", color=color,
                                  lw=1.6, label=wind_label(level))
            for j, (key, name) in enumerate(JOINTS):
                axes[1 + j, col].plot(t, [r[key] for r in rs], color=color, lw=1.2, label=wind_label(level))
        axes[0, col].set_yticks([-1, 0, 1], ["global (-1)", "approach (0)", "tighten (1)"])
        axes[0, col].set_ylim(-1.5, 1.5)
        axes[0, col].set_title(f"(a) {'learned hierarchy' if agent == 'hierarchical' else agent}: active sub-policy")
        axes[0, col].legend(fontsize=7, loc="lower right")
        for j, (_, name) in enumerate(JOINTS):
            axes[1 + j, col].set_ylabel(f"{name} (rad)")
            axes[1 + j, col].grid(alpha=0.3)
        axes[1, col].set_title("(b) joint positions")
        axes[-1, col].set_xlabel("time (s)")
        axes[0, col].grid(alpha=0.3)
    fig.suptitle(title or "Fig. 5 (ours): one target task under several wind loads")
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------------------------------
# Table 2
# --------------------------------------------------------------------------------------------------
def _read(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _f(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def plot_table2(table2_csv: str | Path, paper_csv: str | Path | None = None, title: str = "") -> Any:
    """Table 2 as grouped bars: ours (solid, error bar = std over seeds) and the paper's (hatched)."""
    plt = _plt()
    ours = _read(Path(table2_csv))
    paper = _read(Path(paper_csv)) if paper_csv is not None and Path(paper_csv).is_file() else []
    settings = []
    for r in ours:
        s = (r["damper"], r["difficulty"])
        if s not in settings:
            settings.append(s)
    archs = [a for a in ("hierarchical", "oracle master", "single-policy", "scripted reference")
             if any(r["architecture"] == a for r in ours)]
    metrics = (("success_pct", "success rate (%)"), ("collision_pct", "collision rate (%)"),
               ("path_length", "end-tool path length (m)"), ("completion_time_s", "completion time (s)"))
    series = [("ours", a) for a in archs] + [("paper (reference)", a) for a in ("hierarchical", "single-policy") if paper]
    width = 0.8 / max(1, len(series))
    fig, axes = plt.subplots(1, 4, figsize=(18, 4.5))
    x = np.arange(len(settings))
    for ax, (metric, label) in zip(axes, metrics):
        for i, (src, arch) in enumerate(series):
            rows = ours if src == "ours" else paper
            look = {(r["damper"], r["difficulty"]): r for r in rows if r["architecture"] == arch}
            mean = [_f(look.get(s, {}).get(f"{metric}_mean")) for s in settings]
            std = [_f(look.get(s, {}).get(f"{metric}_std")) for s in settings]
            style = {"color": ARCH_COLOR[arch]}
            if src != "ours":
                style.update(hatch="//", alpha=0.45, edgecolor="black")
            ax.bar(x + (i - (len(series) - 1) / 2) * width, np.nan_to_num(mean), width, yerr=np.nan_to_num(std),
                   capsize=2, label=f"{arch} ({src})", **style)
            for xi, m in zip(x, mean):
                if math.isnan(m):
                    ax.text(xi + (i - (len(series) - 1) / 2) * width, 0, "n/a", rotation=90, ha="center",
                            va="bottom", fontsize=6)
        ax.set_xticks(x, [f"{d}\n{diff}" for d, diff in settings])
        ax.set_title(label)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper right")
    fig.suptitle(title or "Table 2: ours (mean ± std over training seeds) vs paper (reference, hatched)")
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------------------------------
def redraw(artefact: str, folder: str | Path, smooth: int = 20) -> list[Path]:
    """Redraw one artefact's figure from the CSVs in ``folder`` (see the module docstring)."""
    folder = Path(folder)
    if artefact == "fig4":
        out = save(plot_fig4(folder, smooth), folder / "fig4")
        evals = plot_fig4b_eval(folder)
        return out + (save(evals, folder / "fig4b_eval") if evals is not None else [])
    if artefact == "fig5":
        return save(plot_fig5(folder / "trace.csv"), folder / "fig5")
    if artefact == "table2":
        from reproductions.paper_values import SHARED_PATH

        paper = folder / "table2_paper_reference.csv"
        return save(plot_table2(folder / "table2.csv", paper if paper.is_file() else SHARED_PATH), folder / "table2")
    raise ValueError(f"unknown artefact {artefact!r}: allowed fig4, fig5, table2")


if __name__ == "__main__":  # python -m reproductions.plots fig4 results/fig4
    if len(sys.argv) != 3:
        print("usage: python -m reproductions.plots fig4|fig5|table2 FOLDER", file=sys.stderr)
        sys.exit(2)
    for p in redraw(sys.argv[1], sys.argv[2]):
        print(p)
