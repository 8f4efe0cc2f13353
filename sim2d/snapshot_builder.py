"""Build a :class:`~sim2d.snapshot.SceneSnapshot` from a live :class:`~sim2d.episode.Episode`."""
from __future__ import annotations

import numpy as np

from sim2d.episode import Episode
from sim2d.geometry import platform_polygon
from sim2d.snapshot import SceneSnapshot


def build_snapshot(ep: Episode, active_policy: str | None = None, collided: bool = False) -> SceneSnapshot:
    s = ep.state
    world = ep.world
    robot = ep.params.robot
    target = world.damper_now(world.target)
    others = [world.damper_now(k) for k in range(4) if k != world.target]
    head = target.head_at(ep.progress)
    t = ep.targets()
    plat = s.platform
    drop = np.array([np.sin(plat[2]), -np.cos(plat[2])]) * -robot.platform_drop
    half = 0.5 * ep.params.bundle.spacing
    c, si = np.cos(plat[2]), np.sin(plat[2])
    wheels = np.array([plat[:2] + drop + np.array([-half * c, -half * si]), plat[:2] + drop + np.array([half * c, half * si])])
    return SceneSnapshot(
        time_s=float(ep.time),
        conductors=s.conductors.copy(),
        conductors_rest=ep.rest.copy(),
        conductor_radius=ep.params.bundle.radius,
        damper_polygon=target.clamp.copy(),
        bolt_axis=np.stack([head, target.bolt_root]),
        bolt_radius=target.bolt_radius,
        bolt_progress=float(ep.progress),
        platform_polygon=platform_polygon(plat, robot),
        wheels=wheels,
        arm_points=s.pose.chain(),
        link_radius=robot.link_radius,
        tool_keypoints=np.stack([s.pose.tool_left, s.pose.tool_tip]),
        target_tool=t.standoff_tip if active_policy in (None, "global") else t.head,
        wind_velocity=s.wind.copy(),
        active_policy=active_policy,
        collided=collided,
        extra_dampers=[target.weight.copy()] + [p for d in others for p in (d.clamp.copy(), d.weight.copy())],
    )
