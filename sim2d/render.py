"""Matplotlib pictures of the planar scene: one frame, a PNG, an episode GIF.

Everything here reads only a :class:`~sim2d.snapshot.SceneSnapshot` (world-frame metres), never the
physics, so a picture can be redrawn from stored snapshots. Matplotlib is imported inside the
functions (the object-oriented API with the Agg canvas, never ``pyplot``), so importing this module
creates no display state and costs nothing until a frame is asked for.

Speed: :func:`render_rgb` keeps one cached figure per frame size. The static part (axes, ticks,
labels, legend) is drawn once and kept as a pixel background; each frame restores it and draws
only the scene's artists on top (matplotlib "blitting"); the artists themselves are built once and
moved to each snapshot. A 480x480 frame takes about 10 ms.

Nothing is exaggerated unless asked: ``sway_gain`` (default 1) multiplies the drawn displacement of
the conductor circles from their rest positions, and any value other than 1 is printed in the frame.
"""
from __future__ import annotations

import io
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import replace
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
WHEEL_THICKNESS_M = 0.028  #: m, drawn width of a walking wheel seen edge-on (representative)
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
    ax.legend(handles=handles, loc="lower center", ncol=4, fontsize="x-small", frameon=False,
              handlelength=1.2, handletextpad=0.4, columnspacing=0.9, borderaxespad=0.2,
              labelspacing=0.3)


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.hypot(v[0], v[1]))
    return v / n if n > 1e-12 else np.array([1.0, 0.0])


class _SceneArtists:
    """The scene's artists, built once on an Axes and moved to each new snapshot by :meth:`update`.

    Building matplotlib artists costs about as much as drawing them, so the cached frame canvas
    keeps one set and only changes positions, sizes and texts between frames.
    """

    def __init__(self, ax: Axes, show_rest: bool = True) -> None:
        from matplotlib.collections import EllipseCollection, PolyCollection
        from matplotlib.lines import Line2D
        from matplotlib.patches import FancyArrow, Polygon

        self.ax = ax
        self.artists: list[Any] = []
        empty_xy = np.zeros((0, 2))

        def add(artist: Any) -> Any:
            if isinstance(artist, Line2D):
                ax.add_line(artist)
            elif isinstance(artist, PolyCollection | EllipseCollection):
                ax.add_collection(artist, autolim=False)
            else:
                ax.add_artist(artist)
            self.artists.append(artist)
            return artist

        def circles(**kw: Any) -> Any:
            return EllipseCollection([], [], [], units="xy", offsets=empty_xy,
                                     offset_transform=ax.transData, **kw)

        def line(**kw: Any) -> Any:
            return add(Line2D([], [], **kw))

        # line hardware
        self.rest = add(circles(facecolors="none", edgecolors=C_REST, linewidths=0.8,
                                linestyles=[(0, (2, 1.5))], zorder=2))
        self.rest.set_visible(show_rest)
        self.extra = add(PolyCollection([], facecolors=C_EXTRA_DAMPER, edgecolors="#a0a0a0",
                                        linewidths=0.6, zorder=3))
        self.damper = add(Polygon(np.zeros((3, 2)), closed=True, fc=C_DAMPER, ec=C_DAMPER_EDGE,
                                  lw=0.8, zorder=3))
        self.bolt = line(color=C_BOLT, solid_capstyle="butt", zorder=4)
        self.bolt_done = line(color=C_BOLT_DONE, solid_capstyle="butt", zorder=4.1)
        self.bolt_head = line(color="#202020", solid_capstyle="butt", zorder=4.2)
        # robot (wheels under the conductors: the conductor sits in the wheel's groove)
        self.wheels = add(PolyCollection([], facecolors="#d5dde8", edgecolors=C_PLATFORM_EDGE,
                                         linewidths=1.0, zorder=4.5))
        self.cond = add(circles(facecolors=C_CONDUCTOR, edgecolors="black", linewidths=0.5, zorder=5))
        self.platform = add(Polygon(np.zeros((3, 2)), closed=True, fc=C_PLATFORM, ec=C_PLATFORM_EDGE,
                                    lw=0.8, alpha=0.85, zorder=6))
        self.arm = line(color=C_ARM, solid_capstyle="round", solid_joinstyle="round", zorder=7)
        self.joints = line(ls="none", marker="o", mfc="white", mec="#12323f", mew=0.8, zorder=7.5)
        self.base = line(ls="none", marker="s", mfc="#12323f", mec="#12323f", zorder=7.6)
        self.tool = line(color=C_TOOL, solid_capstyle="butt", zorder=8)
        self.keypoints = line(ls="none", marker="o", ms=3.0, mfc="white", mec=C_TOOL, mew=1.0, zorder=8.5)
        self.target = line(ls="none", marker="+", ms=9, mew=1.6, color=C_TARGET, zorder=9)
        # annotations
        self.wind = add(FancyArrow(0.0, 0.0, 1e-3, 0.0, width=0.008, head_width=0.028,
                                   head_length=1e-3, length_includes_head=True, fc=C_WIND, ec=C_WIND,
                                   zorder=9))
        ax_, ay_ = WIND_ARROW_ANCHOR_M
        self.wind_label = add(ax.text(ax_, ay_ - 0.06, "", ha="center", va="top", fontsize="small",
                                      color=C_WIND, zorder=9))
        self.status = add(ax.text(0.02, 0.98, "", transform=ax.transAxes, ha="left", va="top",
                                  fontsize="small", family="monospace", zorder=10,
                                  bbox=dict(boxstyle="round,pad=0.3", fc="white", ec="#b0b0b0",
                                            alpha=0.9)))
        self.alarm = add(ax.text(0.5, 0.98, "COLLISION", transform=ax.transAxes, ha="center",
                                 va="top", fontsize="large", fontweight="bold", color=C_ALARM,
                                 zorder=10))
        self.artists.sort(key=lambda a: a.get_zorder())  # draw_artist ignores zorder: keep the order

    def update(self, snap: SceneSnapshot, sway_gain: float = 1.0) -> list[Any]:
        """Move every artist to ``snap``; returns the artists in drawing order."""
        ppm = _points_per_metre(self.ax)
        r_c = float(snap.conductor_radius)
        rest = np.asarray(snap.conductors_rest, dtype=float)
        cond = np.asarray(snap.conductors, dtype=float)
        cond_drawn = rest + float(sway_gain) * (cond - rest)
        n = len(cond)
        for coll, xy in ((self.rest, rest), (self.cond, cond_drawn)):
            coll.set_offsets(xy)
            coll.set_widths(np.full(len(xy), 2 * r_c))
            coll.set_heights(np.full(len(xy), 2 * r_c))
            coll.set_angles(np.zeros(len(xy)))

        self.extra.set_verts([np.asarray(p, dtype=float) for p in snap.extra_dampers])
        self.damper.set_xy(np.asarray(snap.damper_polygon, dtype=float))

        head, tip = (np.asarray(p, dtype=float) for p in snap.bolt_axis)
        bolt_w = max(2.0 * float(snap.bolt_radius) * ppm, 1.5)
        self.bolt.set_data([head[0], tip[0]], [head[1], tip[1]])
        self.bolt.set_linewidth(bolt_w)
        prog = float(np.clip(snap.bolt_progress, 0.0, 1.0))
        done = tip + prog * (head - tip)  # threaded length engaged, from the tip back to the head
        self.bolt_done.set_data([tip[0], done[0]], [tip[1], done[1]])
        self.bolt_done.set_linewidth(bolt_w)
        self.bolt_done.set_visible(prog > 0.0)
        axis = _unit(tip - head)
        across = np.array([-axis[1], axis[0]])
        half_head = 1.8 * float(snap.bolt_radius)  # hex head about 1.8x the shank diameter across
        h0, h1 = head - half_head * across, head + half_head * across
        self.bolt_head.set_data([h0[0], h1[0]], [h0[1], h1[1]])
        self.bolt_head.set_linewidth(max(0.9 * bolt_w, 2.0))

        # A walking wheel rolls along the line, so in this cross-section it is seen edge-on: a
        # slab WHEEL_THICKNESS_M wide and one diameter tall standing on its conductor.
        wheel_polys = []
        for w in np.asarray(snap.wheels, dtype=float):
            gap = float(np.min(np.hypot(*(cond - w).T))) if n else 0.0
            radius = gap if 0.005 < gap < 0.1 else DEFAULT_WHEEL_RADIUS_M
            bottom = w[1] - radius if 0.005 < gap < 0.1 else w[1] - r_c
            x0, x1 = w[0] - WHEEL_THICKNESS_M / 2, w[0] + WHEEL_THICKNESS_M / 2
            wheel_polys.append(np.array([[x0, bottom], [x1, bottom], [x1, bottom + 2 * radius],
                                         [x0, bottom + 2 * radius]]))
        self.wheels.set_verts(wheel_polys)
        self.platform.set_xy(np.asarray(snap.platform_polygon, dtype=float))

        arm = np.asarray(snap.arm_points, dtype=float)
        link_w = max(2.0 * float(snap.link_radius) * ppm, 2.0)
        self.arm.set_data(arm[:, 0], arm[:, 1])
        self.arm.set_linewidth(link_w)
        self.joints.set_data(arm[1:-1, 0], arm[1:-1, 1])
        self.joints.set_markersize(max(0.55 * link_w, 2.5))
        self.base.set_data(arm[:1, 0], arm[:1, 1])
        self.base.set_markersize(max(0.7 * link_w, 3.0))
        kp = np.asarray(snap.tool_keypoints, dtype=float)
        self.tool.set_data(kp[:, 0], kp[:, 1])
        self.tool.set_linewidth(max(0.8 * link_w, 2.0))
        self.keypoints.set_data(kp[:, 0], kp[:, 1])
        tgt = np.asarray(snap.target_tool, dtype=float)
        self.target.set_data([tgt[0]], [tgt[1]])

        wind = np.asarray(snap.wind_velocity, dtype=float)
        speed = float(np.hypot(wind[0], wind[1]))
        d = wind * WIND_ARROW_M_PER_MPS
        ax_, ay_ = WIND_ARROW_ANCHOR_M
        if speed > 1e-6:
            self.wind.set_data(x=ax_ - d[0] / 2, y=ay_ - d[1] / 2, dx=d[0], dy=d[1],
                               head_length=min(0.03, 0.6 * float(np.hypot(*d))))
        self.wind.set_visible(speed > 1e-6)
        self.wind_label.set_text(f"wind {speed:.1f} m/s")

        lines = [f"t = {snap.time_s:.1f} s", f"policy: {snap.active_policy or '-'}",
                 f"bolt: {100.0 * prog:3.0f} %"]
        if sway_gain != 1.0:
            lines.append(f"conductor sway x{sway_gain:g} (drawn)")
        self.status.set_text("\n".join(lines))
        self.alarm.set_visible(bool(snap.collided))
        return self.artists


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
    if setup_axes:
        _setup_axes(ax)
    ax.apply_aspect()  # final box size, so line widths in metres come out right
    return _SceneArtists(ax, show_rest=show_rest).update(snap, sway_gain=sway_gain)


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
        self.scene = _SceneArtists(self.ax)  # added after the background was saved

    def render(self, snap: SceneSnapshot, show_rest: bool, sway_gain: float) -> np.ndarray:
        self.canvas.restore_region(self.background)
        self.scene.rest.set_visible(show_rest)
        for a in self.scene.update(snap, sway_gain=sway_gain):
            self.ax.draw_artist(a)  # skips invisible artists
        rgb = np.ascontiguousarray(np.asarray(self.canvas.buffer_rgba())[..., :3])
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
    from sim2d.files import atomic_write_bytes

    return atomic_write_bytes(path, _png_bytes(render_rgb(snap, size, sway_gain=sway_gain)))


_GIF_COLOURS = 128  #: palette size of the episode GIFs
_KEY_COLOURS = ("#ffffff", "#000000",  # white first: _to_palette_image relies on it C_CONDUCTOR, C_DAMPER, C_BOLT, C_BOLT_DONE, C_PLATFORM, C_ARM,
                C_TOOL, C_TARGET, C_WIND, C_ALARM)  #: kept exact in the GIF palette


def _gif_palette(samples: list[np.ndarray]) -> np.ndarray:
    """One ``(n, 3)`` palette for a whole GIF: the scene's key colours exactly, plus a median-cut
    palette of a few sample frames for the anti-aliased edges."""
    from matplotlib.colors import to_rgb
    from PIL import Image

    keys = np.array([[round(255 * c) for c in to_rgb(k)] for k in _KEY_COLOURS], dtype=np.int64)
    composite = Image.fromarray(np.concatenate(samples, axis=0))
    cut = composite.quantize(colors=_GIF_COLOURS - len(keys), method=Image.Quantize.MEDIANCUT)
    extra = np.asarray(cut.getpalette()[: 3 * (_GIF_COLOURS - len(keys))], dtype=np.int64).reshape(-1, 3)
    return np.concatenate([keys, extra])


def _to_palette_image(rgb: np.ndarray, palette: np.ndarray) -> Any:
    """Map each pixel to its nearest palette colour (exact where the colour is in the palette).

    Pillow's own ``quantize(palette=...)`` works at reduced precision and turns white into 252 grey.
    """
    from PIL import Image

    codes = ((rgb[..., 0].astype(np.int32) << 16) | (rgb[..., 1].astype(np.int32) << 8) | rgb[..., 2]).ravel()
    index = np.zeros(codes.shape, dtype=np.uint8)  # palette entry 0 is white, most of the frame
    inked = np.flatnonzero(codes != 0xFFFFFF)
    uniq, inverse = np.unique(codes[inked], return_inverse=True)
    colours = np.stack([(uniq >> 16) & 255, (uniq >> 8) & 255, uniq & 255], axis=1).astype(np.int64)
    d2 = ((colours[:, None, :] - palette[None, :, :]) ** 2).sum(axis=2)
    index[inked] = np.argmin(d2, axis=1).astype(np.uint8)[inverse]
    img = Image.fromarray(index.reshape(rgb.shape[:2]), mode="P")
    img.putpalette(palette.astype(np.uint8).ravel().tolist())
    return img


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

    Playback is real time when ``fps * every`` equals the control rate (10 Hz). Frames are turned
    into palette images as they are drawn, so a long episode holds one byte per pixel per frame.
    """
    from sim2d.files import atomic_write_bytes

    if every < 1:
        raise ValueError(f"every must be >= 1, got {every!r}")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps!r}")
    chosen = list(snaps)[::every]
    if not chosen:
        raise ValueError("save_gif needs at least one snapshot")
    samples = [chosen[0], chosen[len(chosen) // 2], chosen[-1]]
    palette = _gif_palette([render_rgb(s, size, sway_gain=sway_gain) for s in samples])
    pal_frames = [_to_palette_image(render_rgb(s, size, sway_gain=sway_gain), palette) for s in chosen]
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
    The episode stops at termination, truncation or ``max_steps`` steps. A step whose ``info``
    reports ``collision`` gets ``collided=True`` in its snapshot.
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
        obs, _, terminated, truncated, info = env.step(np.asarray(action))
        snap = base.snapshot()
        if info.get("collision") and not snap.collided:  # the step's info knows what the scene may not
            snap = replace(snap, collided=True)
        snaps.append(snap)
        if terminated or truncated:
            break
    return snaps
