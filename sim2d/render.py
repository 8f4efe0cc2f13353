"""Matplotlib pictures of the planar scene: one frame, a PNG, an episode GIF.

Everything here reads only a :class:`~sim2d.snapshot.SceneSnapshot` (world-frame metres), never the
physics, so a picture can be redrawn from stored snapshots. Matplotlib is imported inside the
functions (the object-oriented API with the Agg canvas, never ``pyplot``), so importing this module
creates no display state and costs nothing until a frame is asked for.

Speed: :func:`render_rgb` keeps one cached figure per frame size. The static part (axes, ticks,
labels, legend) is drawn once and kept as a pixel background; each frame restores it and draws
only the scene's artists on top (matplotlib "blitting"), about 10-20 ms for a 480x480 frame.

Nothing is exaggerated unless asked: ``sway_gain`` (default 1) multiplies the drawn displacement of
the conductor circles from their rest positions, and any value other than 1 is printed in the frame.
"""
from __future__ import annotations

import io
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sim2d.snapshot import SceneSnapshot

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.axes import Axes

__all__ = [
    "AXIS_LIMIT_M",
    "draw_scene",
    "record_episode",
    "render_rgb",
    "save_gif",
    "save_png",
]

AXIS_LIMIT_M = 0.6  #: m, the frame shows x, y in [-AXIS_LIMIT_M, AXIS_LIMIT_M] around the bundle centre
WIND_ARROW_M_PER_MPS = 0.025  #: m of drawn arrow per m/s of wind speed (5.4 m/s -> 0.135 m)
WIND_ARROW_ANCHOR_M = (0.43, 0.47)  #: m, centre of the wind arrow (upper right corner)
DEFAULT_WHEEL_RADIUS_M = 0.03  #: m, drawn wheel radius when it cannot be read off the snapshot
BASE_SIZE_PX = 480  #: frame width at which the font sizes below are chosen
BASE_DPI = 100.0  #: dpi at BASE_SIZE_PX; other widths scale the dpi so a frame looks the same
_CACHE_SIZES = 4  #: how many frame sizes keep a cached figure

# Colours: quiet greys for the line hardware, one colour per robot part, red only for alarms.
C_CONDUCTOR = "#3c3c3c"
C_REST = "#8a8a8a"
C_DAMPER = "#d9922e"
C_DAMPER_EDGE = "#8a5a14"
C_EXTRA_DAMPER = "#c8c8c8"
C_BOLT = "#7a7a7a"
C_BOLT_DONE = "#2e9e4f"
C_PLATFORM = "#7d9cc0"
C_PLATFORM_EDGE = "#3e5f86"
C_ARM = "#1f6f8b"
C_TOOL = "#8e44ad"
C_TARGET = "#d62728"
C_WIND = "#2b7bd6"
C_ALARM = "#d62728"


# --------------------------------------------------------------------------------------------
# drawing
# --------------------------------------------------------------------------------------------
def _points_per_metre(ax: Axes) -> float:
    """Typographic points per data metre along x (for line widths that match a size in metres)."""
    fig = ax.figure
    x0, x1 = ax.get_xlim()
    pos = ax.get_position()  # figure fraction; with equal aspect this is the drawn box
    width_in = pos.width * fig.get_figwidth()
    if x1 == x0:
        return 1.0
    return width_in * 72.0 / abs(x1 - x0)


def _setup_axes(ax: Axes) -> None:
    """Fixed, equal-aspect limits around the bundle; metre labels; a light grid and a small legend."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    lim = AXIS_LIMIT_M
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, color="#e6e6e6", linewidth=0.6, zorder=0)
    ax.set_axisbelow(True)
    ax.tick_params(length=2.5, pad=2)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    handles = [
        Line2D([], [], marker="o", ls="none", mfc=C_CONDUCTOR, mec=C_CONDUCTOR, label="conductor"),
        Line2D([], [], marker="o", ls="none", mfc="none", mec=C_REST, label="rest position"),
        Patch(fc=C_DAMPER, ec=C_DAMPER_EDGE, label="damper / bolt"),
        Patch(fc=C_PLATFORM, ec=C_PLATFORM_EDGE, label="platform"),
        Line2D([], [], color=C_ARM, lw=3, solid_capstyle="round", label="arm"),
        Line2D([], [], color=C_TOOL, lw=3, label="socket tool"),
        Line2D([], [], marker="+", ls="none", color=C_TARGET, mew=1.5, ms=7, label="tool target"),
    ]
    ax.legend(handles=handles, loc="lower left", fontsize="x-small", frameon=False,
              handlelength=1.4, borderaxespad=0.3, labelspacing=0.25)


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.hypot(v[0], v[1]))
    return v / n if n > 1e-12 else np.array([1.0, 0.0])


def draw_scene(
    ax: Axes,
    snap: SceneSnapshot,
    *,
    show_rest: bool = True,
    sway_gain: float = 1.0,
    setup_axes: bool = True,
) -> list[Any]:
    """Draw one scene on ``ax`` and return the artists it added (in drawing order).

    Args:
        ax: a matplotlib Axes (any figure, any backend).
        snap: the scene, world-frame metres.
        show_rest: draw each conductor's rest (windless) position as a dashed outline.
        sway_gain: multiplies the *drawn* displacement of the conductor circles from rest (only the
            circles; the robot and dampers stay where they are). 1 draws the truth; other values are
            printed in the status box so a magnified picture is never mistaken for a real one.
        setup_axes: set the fixed limits, labels, grid and legend (a caller that keeps its own
            static background, like :func:`render_rgb`, passes False).
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, FancyArrow, Polygon

    if setup_axes:
        _setup_axes(ax)
    ppm = _points_per_metre(ax)
    artists: list[Any] = []

    def add(artist: Any) -> Any:
        if isinstance(artist, Line2D):
            ax.add_line(artist)
        else:
            ax.add_artist(artist)
        artists.append(artist)
        return artist

    r_c = float(snap.conductor_radius)
    rest = np.asarray(snap.conductors_rest, dtype=float)
    cond = np.asarray(snap.conductors, dtype=float)
    cond_drawn = rest + float(sway_gain) * (cond - rest)

    # -- line hardware: rest outlines, dampers, bolt, conductors -----------------------------
    if show_rest:
        for c in rest:
            add(Circle(tuple(c), r_c, fill=False, ec=C_REST, lw=0.8, ls=(0, (2, 1.5)), zorder=2))
    for poly in snap.extra_dampers:
        add(Polygon(np.asarray(poly, dtype=float), closed=True, fc=C_EXTRA_DAMPER, ec="#a0a0a0",
                    lw=0.6, zorder=3))
    add(Polygon(np.asarray(snap.damper_polygon, dtype=float), closed=True, fc=C_DAMPER,
                ec=C_DAMPER_EDGE, lw=0.8, zorder=3))

    head, tip = (np.asarray(p, dtype=float) for p in snap.bolt_axis)
    bolt_w = max(2.0 * float(snap.bolt_radius) * ppm, 1.5)
    add(Line2D([head[0], tip[0]], [head[1], tip[1]], color=C_BOLT, lw=bolt_w,
               solid_capstyle="butt", zorder=4))
    prog = float(np.clip(snap.bolt_progress, 0.0, 1.0))
    if prog > 0.0:  # threaded length engaged, measured from the tip back towards the head
        p = tip + prog * (head - tip)
        add(Line2D([tip[0], p[0]], [tip[1], p[1]], color=C_BOLT_DONE, lw=bolt_w,
                   solid_capstyle="butt", zorder=4.1))
    across = np.array([-_unit(tip - head)[1], _unit(tip - head)[0]])
    half_head = 1.8 * float(snap.bolt_radius)  # hex head about 1.8x the shank diameter across
    h0, h1 = head - half_head * across, head + half_head * across
    add(Line2D([h0[0], h1[0]], [h0[1], h1[1]], color="#202020", lw=max(bolt_w * 0.9, 2.0),
               solid_capstyle="butt", zorder=4.2))

    for c in cond_drawn:
        add(Circle(tuple(c), r_c, fc=C_CONDUCTOR, ec="black", lw=0.5, zorder=5))

    # -- robot: platform and wheels, arm, tool ---------------------------------------------
    add(Polygon(np.asarray(snap.platform_polygon, dtype=float), closed=True, fc=C_PLATFORM,
                ec=C_PLATFORM_EDGE, lw=0.8, alpha=0.85, zorder=6))
    for w in np.asarray(snap.wheels, dtype=float):
        # A walking wheel sits on its conductor: its radius is the gap to the nearest conductor.
        gap = float(np.min(np.hypot(*(cond - w).T))) - r_c
        r_w = gap if 0.005 < gap < 0.1 else DEFAULT_WHEEL_RADIUS_M
        add(Circle(tuple(w), r_w, fill=False, ec=C_PLATFORM_EDGE, lw=1.4, zorder=6.5))
        add(Line2D([w[0]], [w[1]], marker="o", ms=2.0, color=C_PLATFORM_EDGE, zorder=6.5))

    arm = np.asarray(snap.arm_points, dtype=float)
    link_w = max(2.0 * float(snap.link_radius) * ppm, 2.0)
    add(Line2D(arm[:, 0], arm[:, 1], color=C_ARM, lw=link_w, solid_capstyle="round",
               solid_joinstyle="round", zorder=7))
    add(Line2D(arm[:-1, 0], arm[:-1, 1], ls="none", marker="o", ms=max(link_w * 0.55, 2.5),
               mfc="white", mec="#12323f", mew=0.8, zorder=7.5))
    add(Line2D([arm[0, 0]], [arm[0, 1]], ls="none", marker="s", ms=max(link_w * 0.7, 3.0),
               mfc="#12323f", mec="#12323f", zorder=7.6))

    kp = np.asarray(snap.tool_keypoints, dtype=float)
    add(Line2D(kp[:, 0], kp[:, 1], color=C_TOOL, lw=max(link_w * 0.8, 2.0),
               solid_capstyle="butt", zorder=8))
    add(Line2D(kp[:, 0], kp[:, 1], ls="none", marker="o", ms=3.0, mfc="white", mec=C_TOOL,
               mew=1.0, zorder=8.5))

    tgt = np.asarray(snap.target_tool, dtype=float)
    add(Line2D([tgt[0]], [tgt[1]], ls="none", marker="+", ms=9, mew=1.6, color=C_TARGET, zorder=9))

    # -- wind arrow, length proportional to speed ----------------------------------------------
    wind = np.asarray(snap.wind_velocity, dtype=float)
    speed = float(np.hypot(wind[0], wind[1]))
    ax_, ay_ = WIND_ARROW_ANCHOR_M
    if speed > 1e-6:
        d = wind * WIND_ARROW_M_PER_MPS
        add(FancyArrow(ax_ - d[0] / 2, ay_ - d[1] / 2, d[0], d[1], width=0.008, head_width=0.028,
                       head_length=min(0.03, 0.6 * float(np.hypot(*d))), length_includes_head=True,
                       fc=C_WIND, ec=C_WIND, zorder=9))
    add(ax.text(ax_, ay_ - 0.06, f"wind {speed:.1f} m/s", ha="center", va="top",
                fontsize="small", color=C_WIND, zorder=9))

    # -- status box --------------------------------------------------------------------------
    lines = [f"t = {snap.time_s:.1f} s", f"policy: {snap.active_policy or '-'}",
             f"bolt: {100.0 * prog:3.0f} %"]
    if sway_gain != 1.0:
        lines.append(f"conductor sway x{sway_gain:g} (drawn)")
    add(ax.text(0.02, 0.98, "\n".join(lines), transform=ax.transAxes, ha="left", va="top",
                fontsize="small", family="monospace", zorder=10,
                bbox=dict(boxstyle="round,pad=0.3", fc="white", ec="#b0b0b0", alpha=0.9)))
    if snap.collided:
        add(ax.text(0.5, 0.98, "COLLISION", transform=ax.transAxes, ha="center", va="top",
                    fontsize="large", fontweight="bold", color=C_ALARM, zorder=10))
    return artists


# --------------------------------------------------------------------------------------------
# frames
# --------------------------------------------------------------------------------------------
class _FrameCanvas:
    """One cached Agg figure of a fixed pixel size, with its static background saved as pixels."""

    def __init__(self, size: tuple[int, int]) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        width, height = size
        self.size = (int(width), int(height))
        dpi = BASE_DPI * width / BASE_SIZE_PX
        self.fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi, facecolor="white")
        self.canvas = FigureCanvasAgg(self.fig)
        self.ax = self.fig.add_axes((0.14, 0.09, 0.82, 0.88))
        _setup_axes(self.ax)
        self.canvas.draw()  # applies the aspect (shrinks the box) so later positions are final
        self.background = self.canvas.copy_from_bbox(self.fig.bbox)

    def render(self, snap: SceneSnapshot, show_rest: bool, sway_gain: float) -> np.ndarray:
        self.canvas.restore_region(self.background)
        artists = draw_scene(self.ax, snap, show_rest=show_rest, sway_gain=sway_gain,
                             setup_axes=False)
        try:
            for a in sorted(artists, key=lambda a: a.get_zorder()):  # draw_artist ignores zorder
                self.ax.draw_artist(a)
            buf = np.asarray(self.canvas.buffer_rgba())
            rgb = np.ascontiguousarray(buf[..., :3])
        finally:
            for a in artists:
                a.remove()
        return _fit(rgb, self.size)


def _fit(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Crop or white-pad to exactly (height, width) (guards against dpi rounding by one pixel)."""
    width, height = size
    if rgb.shape[:2] == (height, width):
        return rgb
    out = np.full((height, width, 3), 255, dtype=np.uint8)
    h, w = min(height, rgb.shape[0]), min(width, rgb.shape[1])
    out[:h, :w] = rgb[:h, :w]
    return out


_CANVASES: OrderedDict[tuple[int, int], _FrameCanvas] = OrderedDict()


def _canvas_for(size: tuple[int, int]) -> _FrameCanvas:
    key = (int(size[0]), int(size[1]))
    if key[0] < 64 or key[1] < 64:
        raise ValueError(f"frame size {size!r} too small: need at least 64x64 pixels")
    fc = _CANVASES.get(key)
    if fc is None:
        fc = _FrameCanvas(key)
        _CANVASES[key] = fc
        while len(_CANVASES) > _CACHE_SIZES:
            _CANVASES.popitem(last=False)
    else:
        _CANVASES.move_to_end(key)
    return fc


def render_rgb(
    snap: SceneSnapshot,
    size: tuple[int, int] = (480, 480),
    *,
    show_rest: bool = True,
    sway_gain: float = 1.0,
) -> np.ndarray:
    """The scene as an ``(H, W, 3)`` uint8 image; ``size`` is ``(width, height)`` in pixels."""
    return _canvas_for(size).render(snap, show_rest, sway_gain)


def _png_bytes(rgb: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def save_png(
    snap: SceneSnapshot,
    path: str | Path,
    *,
    size: tuple[int, int] = (720, 720),
    sway_gain: float = 1.0,
) -> Path:
    """Write one frame as a PNG, atomically; returns the path."""
    from agents.io import atomic_write_bytes

    return atomic_write_bytes(path, _png_bytes(render_rgb(snap, size, sway_gain=sway_gain)))


def save_gif(
    snaps: Sequence[SceneSnapshot],
    path: str | Path,
    fps: float = 10,
    every: int = 1,
    *,
    size: tuple[int, int] = (480, 480),
    sway_gain: float = 1.0,
) -> Path:
    """Write every ``every``-th snapshot as one GIF frame at ``fps`` frames per second, atomically.

    Playback is real time when ``fps * every`` equals the control rate (10 Hz).
    """
    from PIL import Image

    from agents.io import atomic_write_bytes

    if every < 1:
        raise ValueError(f"every must be >= 1, got {every!r}")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps!r}")
    chosen = list(snaps)[::every]
    if not chosen:
        raise ValueError("save_gif needs at least one snapshot")
    frames = [Image.fromarray(render_rgb(s, size, sway_gain=sway_gain)) for s in chosen]
    # One shared palette (from the first frame) keeps colours steady and encoding fast.
    first = frames[0].quantize(colors=128, method=Image.Quantize.MEDIANCUT)
    pal_frames = [first] + [f.quantize(palette=first, dither=Image.Dither.NONE) for f in frames[1:]]
    buf = io.BytesIO()
    pal_frames[0].save(buf, format="GIF", save_all=True, append_images=pal_frames[1:],
                       duration=max(int(round(1000.0 / fps)), 20), loop=0, disposal=1)
    return atomic_write_bytes(path, buf.getvalue())


# --------------------------------------------------------------------------------------------
# episodes
# --------------------------------------------------------------------------------------------
def record_episode(env: Any, policy: Any, seed: int | None, max_steps: int) -> list[SceneSnapshot]:
    """Run one episode and return the snapshot after reset and after every step.

    ``policy`` is anything with ``predict(obs, deterministic)`` (bare action or SB3's
    ``(action, state)`` tuple); a ``reset()`` method, if it has one, is called after the env reset.
    The episode stops at termination, truncation or ``max_steps`` steps.
    """
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps!r}")
    base = env.unwrapped
    obs, _ = env.reset(seed=seed)
    if callable(getattr(policy, "reset", None)):
        policy.reset()
    snaps = [base.snapshot()]
    for _ in range(max_steps):
        action = policy.predict(obs, deterministic=True)
        if isinstance(action, tuple):
            action = action[0]
        obs, _, terminated, truncated, _ = env.step(np.asarray(action))
        snaps.append(base.snapshot())
        if terminated or truncated:
            break
    return snaps
