"""Rendering: frames from hand-made snapshots, PNG/GIF files, the episode recorder, a real env frame."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from PIL import Image

from sim2d import render
from sim2d.snapshot import SceneSnapshot

HALF = 0.225  # m, half the sub-conductor spacing


def make_snapshot(t: float = 1.0, progress: float = 0.3, collided: bool = False) -> SceneSnapshot:
    """A plausible scene: damper under the lower-right conductor, arm reaching for its bolt."""
    rest = np.array([[-HALF, HALF], [HALF, HALF], [-HALF, -HALF], [HALF, -HALF]])
    sway = np.array([0.02 * np.sin(t), 0.004 * np.cos(t)])
    cond = rest + sway
    c = cond[3]
    damper = c + np.array([[-0.02, 0.0], [0.02, 0.0], [0.025, -0.06], [0.0, -0.09], [-0.025, -0.06]])
    bolt = np.array([c + [-0.04, -0.045], c + [0.03, -0.045]])
    platform = np.array([[-0.2, 0.17], [0.2, 0.17], [0.2, 0.12], [-0.2, 0.12]]) + sway
    arm = np.array([[0.0, 0.12], [0.0, 0.05], [0.15, -0.05], [0.12, -0.2], bolt[0] + [-0.06, 0.0]])
    return SceneSnapshot(
        time_s=t,
        conductors=cond,
        conductors_rest=rest,
        conductor_radius=0.0134,
        damper_polygon=damper,
        bolt_axis=bolt,
        bolt_radius=0.006,
        bolt_progress=progress,
        platform_polygon=platform,
        wheels=np.array([cond[0] + [0.0, 0.03], cond[1] + [0.0, 0.03]]),
        arm_points=arm,
        link_radius=0.02,
        tool_keypoints=np.array([bolt[0] + [-0.09, 0.0], bolt[0] + [-0.03, 0.0]]),
        target_tool=bolt[0] + [-0.06, 0.0],
        wind_velocity=np.array([3.2, -0.5]),
        active_policy="approach",
        collided=collided,
        extra_dampers=[cond[2] + np.array([[-0.02, 0.0], [0.02, 0.0], [0.02, -0.07], [-0.02, -0.07]])],
    )


def test_import_creates_no_display_state():
    code = "import sys, sim2d.render; assert 'matplotlib' not in sys.modules, 'matplotlib imported eagerly'"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("size", [(480, 480), (640, 360)])
def test_render_rgb_shape_dtype_not_blank(size):
    img = render.render_rgb(make_snapshot(collided=True), size=size)
    assert img.shape == (size[1], size[0], 3)
    assert img.dtype == np.uint8
    assert img.std() > 20.0  # not a blank canvas
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20  # many colours were drawn


def test_frames_do_not_accumulate_and_follow_the_scene():
    a, b = make_snapshot(t=0.0), make_snapshot(t=2.0, progress=0.9)
    first = render.render_rgb(a)
    render.render_rgb(b)
    assert np.array_equal(render.render_rgb(a), first)  # the cached figure keeps nothing between frames
    assert not np.array_equal(render.render_rgb(b), first)


def test_collision_and_sway_gain_are_visible():
    snap = make_snapshot()
    base = render.render_rgb(snap)
    assert not np.array_equal(render.render_rgb(replace(snap, collided=True)), base)
    assert not np.array_equal(render.render_rgb(snap, sway_gain=5.0), base)


def test_draw_scene_on_a_caller_axes():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    artists = render.draw_scene(ax, make_snapshot(), show_rest=False)
    assert artists and ax.get_xlim() == (-render.AXIS_LIMIT_M, render.AXIS_LIMIT_M)
    assert ax.get_xlabel() == "x [m]"
    fig.canvas.draw()


def test_save_png_and_gif(tmp_path):
    png = render.save_png(make_snapshot(), tmp_path / "sub" / "scene.png")
    with Image.open(png) as im:
        assert im.format == "PNG" and im.size == (720, 720)
    snaps = [make_snapshot(t=0.1 * i, progress=i / 7) for i in range(7)]
    gif = render.save_gif(snaps, tmp_path / "episode.gif", fps=5, every=2)
    with Image.open(gif) as im:
        assert im.format == "GIF"
        assert im.n_frames == 4  # frames 0, 2, 4, 6
        assert im.info["duration"] == 200
    assert not list(tmp_path.glob(".*.tmp"))  # atomic writes leave no temporary files
    with pytest.raises(ValueError):
        render.save_gif(snaps, tmp_path / "bad.gif", every=0)


class _FakeEnv:
    """Three steps, then terminated; counts resets."""

    def __init__(self):
        self.unwrapped = self
        self.t = 0
        self.seeds: list[int | None] = []

    def reset(self, seed=None):
        self.t, _ = 0, self.seeds.append(seed)
        return np.zeros(2, dtype=np.float32), {}

    def step(self, action):
        assert action.shape == (2,)
        self.t += 1
        return np.zeros(2, dtype=np.float32), 0.0, self.t >= 3, False, {"collision": self.t >= 3}

    def snapshot(self):
        return make_snapshot(t=0.1 * self.t)


class _SB3StylePolicy:
    def predict(self, obs, deterministic=True):
        return np.zeros(2, dtype=np.float32), None


def test_record_episode_stops_at_termination_and_at_max_steps():
    env = _FakeEnv()
    snaps = render.record_episode(env, _SB3StylePolicy(), seed=7, max_steps=100)
    assert env.seeds == [7] and len(snaps) == 4 and snaps[-1].time_s == pytest.approx(0.3)
    assert [s.collided for s in snaps] == [False, False, False, True]  # taken from the step's info
    assert len(render.record_episode(env, _SB3StylePolicy(), seed=1, max_steps=2)) == 3


def _make_env_or_skip():
    try:
        from sim2d import make_env
    except ImportError as exc:
        pytest.skip(f"sim2d.make_env not importable yet: {exc}")
    return make_env


def test_real_env_frame(tmp_path):
    make_env = _make_env_or_skip()
    env = make_env("global")
    try:
        env.reset(seed=0)
        snap = env.unwrapped.snapshot()
    finally:
        env.close()
    assert isinstance(snap, SceneSnapshot)
    img = render.render_rgb(snap)
    assert img.shape == (480, 480, 3) and img.std() > 20.0
    render.save_png(snap, tmp_path / "real.png")


def _cli_main_or_skip():
    try:
        from plmr_cli.main import main
    except ImportError as exc:
        pytest.skip(f"plmr_cli.main not importable: {exc}")
    return main


@pytest.mark.parametrize("args", [["--wind", "-1"], ["--damper", "FD-9"], ["--policy", "nope"], ["--every", "0"]])
def test_cli_bad_values_exit_2(args, capsys):
    main = _cli_main_or_skip()
    assert main(["render", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err and len(err.splitlines()) == 1


@pytest.mark.parametrize("args", [["--controller", "/nonexistent/agent.ckpt"], ["--frame", "99", "--max-steps", "2"]])
def test_cli_bad_controller_or_frame_exit_2(args, capsys, tmp_path):
    _make_env_or_skip()
    main = _cli_main_or_skip()
    args = [*args, "--png", str(tmp_path / "s.png"), "--gif", str(tmp_path / "e.gif")]
    assert main(["render", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err and len(err.splitlines()) == 1


def test_cli_writes_png_and_gif(tmp_path):
    _make_env_or_skip()
    main = _cli_main_or_skip()
    try:
        from sim2d.scripted import ScriptedController  # noqa: F401
    except ImportError as exc:
        pytest.skip(f"sim2d.scripted not importable yet: {exc}")
    png, gif = tmp_path / "s.png", tmp_path / "e.gif"
    assert main(["render", "--max-steps", "5", "--png", str(png), "--gif", str(gif)]) == 0
    with Image.open(gif) as im:
        assert 1 <= im.n_frames <= 6
    with Image.open(png) as im:
        assert im.format == "PNG"
