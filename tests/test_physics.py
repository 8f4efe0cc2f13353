"""Physics checks of sim2d against hand calculation (eq. 6, eq. 11, passivity, bundle sway, contacts)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim2d import geometry
from sim2d.params import AIR_DENSITY, SceneParams, get_damper
from sim2d.wind import WindField, WindSpec, aero_forces, conductor_coefficients
from sim2d.world import World

Q_FREE = np.array([-1.57, 0.3, 1.0, 0.5])


def make_world(speed: float = 0.0, angle: float = 0.0, q=Q_FREE, turbulence: float = 0.0, seed: int = 0) -> World:
    spec = WindSpec(speed, angle, turbulence_intensity=turbulence, direction_std=0.0 if turbulence == 0 else 0.15)
    return World(SceneParams(), get_damper("FD-5"), ["inward"] * 4, 3, np.asarray(q, float),
                 WindField(spec, np.random.default_rng(seed)))


def test_eq6_drag_on_fixed_conductor_matches_formula():
    """0.5 * rho * A * |v|^2 * C_d on a conductor held still in a steady 5.4 m/s cross wind."""
    world = make_world(speed=5.4)
    b = world.params.bundle
    for body in world.conductors:
        body.velocity = (0.0, 0.0)
    world._state = world._gather()
    world._loads()
    area = b.conductor_diameter * b.effective_length
    expected = 0.5 * AIR_DENSITY * area * 5.4 ** 2 * b.drag_coefficient
    f = world.applied_conductor_wind
    np.testing.assert_allclose(f[:, 0], expected, rtol=0.01)
    np.testing.assert_allclose(f[:, 1], 0.0, atol=0.01 * expected)  # C_l(0) = 0


def test_eq6_drag_and_lift_directions_at_an_angle():
    v = np.array([[3.0, 4.0]])  # |v| = 5
    f = aero_forces(v, np.array([2.0]), np.array([1.2]), np.array([0.3]))[0]
    q = 0.5 * AIR_DENSITY * 2.0 * 25.0
    e_d, e_l = v[0] / 5.0, np.array([-4.0, 3.0]) / 5.0
    np.testing.assert_allclose(f, q * (1.2 * e_d + 0.3 * e_l), rtol=1e-12)
    cd, cl = conductor_coefficients(np.array([math.pi / 4]), 1.0, 0.08)
    assert cd[0] == 1.0 and abs(cl[0] - 0.08) < 1e-12


def test_body_moving_with_the_wind_feels_no_drag():
    world = make_world(speed=4.0, angle=0.7)
    wind = world.last_wind
    for body in world.conductors:
        body.velocity = tuple(wind)
    world._state = world._gather()
    world._loads()
    np.testing.assert_allclose(world.applied_conductor_wind, 0.0, atol=1e-12)
    assert np.all(aero_forces(np.zeros((3, 2)), np.ones(3), np.ones(3), np.ones(3)) == 0.0)


def test_energy_never_grows_without_wind_and_torques():
    world = make_world(speed=0.0)  # released from a non-equilibrium start
    energies = [world.mechanical_energy()]
    for _ in range(300):
        world.step(np.zeros(4))
        energies.append(world.mechanical_energy())
    energies = np.array(energies)
    assert energies[-1] < energies[0]
    assert energies.max() <= energies[0] + 5e-3  # integrator ripple only (J)
    world.settle(30)  # at rest: energy stays flat
    e0 = world.mechanical_energy()
    for _ in range(100):
        world.step(np.zeros(4))
        assert world.mechanical_energy() <= e0 + 1e-5


def test_bundle_sway_under_beaufort3_within_design_targets():
    """DESIGN.md sec. 2: mean lateral offset 1-3 cm, fluctuating sway 1-5 cm at 0.1-1 Hz, at 5.4 m/s."""
    world = make_world(speed=5.4, turbulence=0.2, seed=3)
    rest = np.array(world.params.bundle.rest_positions())
    xs = []
    for _ in range(900):
        world.step(np.zeros(4))
        xs.append(world.read().conductors[:, 0] - rest[:, 0])
    xs = np.array(xs)[150:]
    mean = xs.mean(axis=0)
    sway = np.percentile(xs, 95, axis=0) - np.percentile(xs, 5, axis=0)
    assert np.all((mean > 0.01) & (mean < 0.03)), mean
    assert np.all((sway > 0.01) & (sway < 0.05)), sway
    freqs = np.fft.rfftfreq(len(xs), 0.1)
    power = np.abs(np.fft.rfft(xs[:, 2] - xs[:, 2].mean())) ** 2
    band = (freqs >= 0.1) & (freqs <= 1.0)
    assert power[band].sum() > 0.5 * power[1:].sum()


def test_eq11_coaxiality_hand_case():
    # bolt axis along x through (0, 0); key points at heights 3 mm and 5 mm
    eps = geometry.coaxiality_error(np.array([0.2, 0.003]), np.array([0.1, -0.005]),
                                    np.array([0.08, 0.0]), np.array([0.0, 0.0]))
    assert eps == pytest.approx(0.005)
    # a tilted axis: distance of (0, 1) from the line y = x is 1/sqrt(2)
    eps = geometry.coaxiality_error(np.array([0.0, 1.0]), np.array([1.0, 1.0]), np.array([1.0, 1.0]),
                                    np.array([0.0, 0.0]))
    assert eps == pytest.approx(1 / math.sqrt(2))


def _pose_through(world: World, point: np.ndarray) -> np.ndarray:
    """A configuration whose forearm passes through ``point`` (IK of the wrist beyond it)."""
    state = world.read()
    robot = world.params.robot
    for base in np.linspace(robot.joint_lower[0], robot.joint_upper[0], 40):
        for ang in np.linspace(-math.pi, math.pi, 24, endpoint=False):
            for q in geometry.inverse_kinematics(point, ang, state.platform, robot, float(base)):
                return q
    raise AssertionError("no configuration found")


def test_known_collision_is_reported_by_geometry_and_simulator():
    world = make_world()
    conductor = world.read().conductors[3]
    q = _pose_through(world, conductor)  # the tool tip inside sub-conductor 3
    world.set_q(q)
    state = world.read()
    hits = geometry.collisions(state.pose, world.scene_geometry(state, 0.0), world.params.robot)
    assert any("conductor3" in h for h in hits)
    world.step(np.zeros(4))
    assert any("conductor3" in "-".join(pair) for pair in world.contacts_since())


def test_known_free_configuration_is_not_a_collision():
    from sim2d.episode import Episode

    ep = Episode("FD-5", "low", wind=0.0)
    ep.reset(np.random.default_rng(11), "free")  # sampled collision-free with a 1 cm margin
    world, state = ep.world, ep.state
    assert geometry.collisions(state.pose, world.scene_geometry(state, 0.0), world.params.robot) == []
    for _ in range(5):
        world.step(np.zeros(4))
    assert world.contacts_since() == set() and world.self_collisions() == []


def test_self_collision_of_non_adjacent_links():
    robot = SceneParams().robot
    platform = np.array([0.0, 0.12, 0.0])
    q = np.array([-math.pi / 2, 0.0, 2.7, 2.7])  # folded back onto itself
    pose = geometry.forward_kinematics(q, platform, robot)
    scene_world = make_world()
    scene = scene_world.scene_geometry(scene_world.read(), 0.0)
    hits = geometry.collisions(pose, scene, robot)
    assert any(h in ("upper_arm-tool", "upper_arm-wrist_link", "base_link-tool", "base_link-wrist_link",
                     "base_link-forearm") for h in hits), hits


def test_geometry_agrees_with_simulator_contacts_on_random_configurations():
    world = make_world()
    robot = world.params.robot
    rng = np.random.default_rng(7)
    lo, hi = np.array(robot.joint_lower), np.array(robot.joint_upper)
    agree = total = 0
    for _ in range(60):
        w = make_world()
        q = rng.uniform(lo, hi)
        w.set_q(q)
        state = w.read()
        geo = bool(geometry.collisions(state.pose, w.scene_geometry(state, 0.0), robot))
        w.step(np.zeros(4))
        sim = bool(w.contacts_since()) or bool(w.self_collisions())
        agree += geo == sim
        total += 1
    assert agree / total >= 0.9  # differences only at grazing contacts after the first step's sway


def test_inlined_eq6_on_the_conductors_equals_aero_forces():
    """World._loads inlines eq. 6 for speed; on the conductor nodes it equals sim2d.wind.aero_forces with
    conductor_coefficients, for moving conductors and an oblique wind (drag and lift)."""
    world = make_world(speed=4.0, angle=0.9)
    b = world.params.bundle
    rng = np.random.default_rng(3)
    for body in world.conductors:
        body.velocity = tuple(rng.normal(0.0, 0.5, 2))
    world._state = world._gather()
    world._loads()
    v_rel = np.array([world.last_wind - np.array(body.velocity) for body in world.conductors])
    sigma = np.arctan2(v_rel[:, 1], v_rel[:, 0])
    cd, cl = conductor_coefficients(sigma, b.drag_coefficient, b.lift_amplitude)
    area = np.full(4, b.conductor_diameter * b.effective_length)
    np.testing.assert_allclose(world.applied_conductor_wind, aero_forces(v_rel, area, cd, cl), rtol=1e-9, atol=1e-12)


def test_bundle_free_sway_frequency_matches_the_documented_formula():
    """docs/departures.md M2: k_x plus the pendulum term T/L of the pre-tensioned 1 m vertical springs, the
    robot's mass carried: f = sqrt(4 k_x / (4 m + m_r) + g / L) / 2 pi = 0.70 Hz (not the 0.6 Hz of k_x alone)."""
    from sim2d.params import bundle_sway_frequency

    documented = bundle_sway_frequency()
    assert documented == pytest.approx(0.70, abs=0.005)
    world = make_world()  # no wind: a free oscillation from a lateral kick of the bundle and the robot
    for body in (*world.conductors, world.platform):
        body.velocity = (0.05, 0.0)
    dt = 0.1
    xs = []
    for _ in range(300):
        world.step(np.zeros(4))
        xs.append(world.read().conductors[:, 0].mean())
    x = np.array(xs) - np.mean(xs[100:])
    t = dt * np.arange(1, len(x) + 1)
    i = np.nonzero(np.sign(x[:-1]) != np.sign(x[1:]))[0]
    crossings = t[i] - x[i] * dt / (x[i + 1] - x[i])  # linear interpolation
    assert len(crossings) > 30
    measured = (len(crossings) - 1) / (2.0 * (crossings[-1] - crossings[0]))
    assert measured == pytest.approx(documented, rel=0.02)
    assert abs(measured - world.params.bundle.lateral_frequency) > 0.08  # the node's spring alone is not it


@pytest.mark.parametrize(("policy", "settles"), [("global", 1), ("approach", 2), ("tighten", 2)])
def test_after_a_reset_the_wind_clock_leads_the_episode_by_the_settling(policy, settles):
    """docs/departures.md M6: World.settle() steps the wind 1 s, not the world's clock."""
    import sim2d

    env = sim2d.make_env(policy, difficulty="high")
    env.reset(seed=1)
    episode = env.unwrapped.episode
    assert episode.time == episode.world.time == 0.0
    lead = episode.world.wind.time - episode.world.time
    assert lead == pytest.approx(settles * 1.0)  # (seed 1: the first start drawn is free of collisions)
