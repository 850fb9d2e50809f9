"""The 3D tabletop tasks (Push3D-v0, Shape3D-v0): the body settled on the table, the
observed surface points, the cylinder's and the sphere's drive, task logic, keywords,
frames and depth images. (Checkers, determinism, pickling and the native batch run
for every id in test_envs.py and test_vector.py.)"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import gradelastic_env  # noqa: F401
from gradelastic_env.envs.features import farthest_points
from gradelastic_env.envs.shape3d import ScriptedPress, press_recipe

PUSH3D, SHAPE3D = "GradElastic/Push3D-v0", "GradElastic/Shape3D-v0"


@pytest.mark.parametrize("env_id", [PUSH3D, SHAPE3D])
def test_every_episode_starts_at_rest_on_the_table(env_id):
    env = gym.make(env_id)
    base = env.unwrapped
    shapes = []
    for seed in (0, 1):
        env.reset(seed=seed)
        x = base.world.positions
        assert np.all(base.world.velocities == 0.0)
        # resting on the table: its lowest vertices at the floor, none below it
        assert abs(x[:, 2].min()) < 1e-9
        rel = x - np.array([*base.body_centre()[:2], 0.0])
        yaw = getattr(base, "target_angle", 0.0)  # Shape3D turns the body with its target
        c, s = np.cos(yaw), np.sin(yaw)
        shapes.append(rel @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
    # the same settled shape every episode, moved in the table's plane (and turned)
    np.testing.assert_allclose(shapes[0], shapes[1], atol=1e-12)
    # and it stays at rest when nothing touches it (the settling was done)
    env.reset(seed=2)
    still = np.zeros(env.action_space.shape, dtype=np.float32)
    start = base.world.positions.copy()
    for _ in range(20):
        env.step(still)
    assert np.abs(base.world.positions - start).max() < 0.01 * base.config["body_diameter"]


def test_surface_points_are_spread_and_stable():
    env = gym.make(PUSH3D, surface_points=24)
    base = env.unwrapped
    assert len(base._surface) == 24 and len(set(base._surface.tolist())) == 24
    assert set(base._surface.tolist()) <= set(base.mesh.surface_vertices.tolist())
    assert env.observation_space.shape == (3 * 24 + 14,)
    # the same vertices for a new env (farthest-point sampling is deterministic)
    assert np.array_equal(gym.make(PUSH3D, surface_points=24).unwrapped._surface, base._surface)
    every = gym.make(PUSH3D, surface_points=None).unwrapped
    assert np.array_equal(np.sort(every._surface), every.mesh.surface_vertices)
    # spread: the sampled points cover the surface far better than the first 24 ids
    rest = np.asarray(base.mesh.rest_positions)
    surf = rest[base.mesh.surface_vertices]

    def coverage(ids):
        return np.max(np.min(np.linalg.norm(surf[:, None] - rest[ids][None], axis=2), axis=1))

    assert coverage(base._surface) < 0.5 * coverage(base.mesh.surface_vertices[:24])


def test_farthest_points_against_a_plain_loop():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(50, 3))
    got = farthest_points(points, 10)
    chosen = [int(np.argmax(np.linalg.norm(points - points.mean(0), axis=1)))]
    while len(chosen) < 10:
        gaps = np.min(np.linalg.norm(points[:, None] - points[chosen][None], axis=2), axis=1)
        chosen.append(int(np.argmax(gaps)))
    assert got.tolist() == chosen
    assert farthest_points(points, 80).tolist() == list(range(50))


def test_the_cylinder_pushes_the_body_across_the_table():
    env = gym.make(PUSH3D)
    base = env.unwrapped
    env.reset(seed=0)
    body = base.body_centre()
    # the cylinder behind the body (-x), then driven straight at it
    base._place(body[:2], np.array([body[0] - 0.4, body[1], 0.0]))
    for _ in range(30):
        obs, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
        assert not info["diverged"]
        assert base.world.manipulator_position[2] == 0.0  # it stays on the table
    moved = base.body_centre() - body
    assert moved[0] > 0.2 and abs(moved[1]) < 0.5 * moved[0]
    # nothing through the table: the self-contact projections, which run after the
    # table's, leave a vertex at most 2.7e-4 below it here (0.5% of a voxel)
    assert base.world.positions[:, 2].min() > -1e-3


def test_push3d_success_when_the_body_is_on_the_goal():
    env = gym.make(PUSH3D)
    base = env.unwrapped
    env.reset(seed=0)
    base._place(base.goal.copy(), np.array([-0.8, -0.8, 0.0]) if base.goal[0] > 0
                else np.array([0.8, 0.8, 0.0]))
    base._distance = base._goal_distance()
    _, reward, terminated, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert terminated and info["is_success"] and info["reward_success"] == 10.0
    assert info["distance"] < base.config["goal_tolerance"]


def test_no_vertex_ends_a_step_inside_the_table_or_a_wall():
    # the self-contact's projections run after the vertex pass has put every vertex on
    # the allowed side of the table and walls; they must not leave one behind it (before
    # the walls were held within the passes: 165 of these 1,000 random Push3D-v0 steps
    # ended with a vertex up to 0.0011 m inside the table, from the fourth episode on)
    env = gym.make(PUSH3D)
    env.reset(seed=0)
    env.action_space.seed(0)
    world = env.unwrapped.world
    normals = np.array([np.asarray(p.normal, dtype=float) / np.linalg.norm(p.normal)
                        for p in world.planes])
    offsets = np.array([p.offset / np.linalg.norm(p.normal) for p in world.planes])
    assert len(offsets) == 5  # the table and the arena's four walls
    deepest = 0.0
    for _ in range(1000):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        deepest = min(deepest, float((world.positions @ normals.T - offsets).min()))
        if terminated or truncated:
            env.reset()
    assert deepest >= 0.0


def test_the_sphere_stays_above_the_table_and_inside_the_arena():
    env = gym.make(SHAPE3D)
    base = env.unwrapped
    env.reset(seed=0)
    low, high = base._drive_low, base._drive_high
    assert low[2] == base._radius
    for action in ([0.0, 0.0, -1.0], [1.0, 1.0, 1.0], [-1.0, -1.0, 1.0]):
        for _ in range(80):
            env.step(np.array(action, dtype=np.float32))
            p = base.world.manipulator_position
            assert np.all(p >= low - 1e-12) and np.all(p <= high + 1e-12)
    assert base.world.manipulator_position[2] == pytest.approx(high[2])


def test_every_default_target_starts_below_the_threshold_and_keeps_the_volume():
    env = gym.make(SHAPE3D)
    base = env.unwrapped
    seen = set()
    for seed in range(12):
        _, info = env.reset(seed=seed)
        seen.add(base.target_kind)
        assert info["iou"] < base.config["success_threshold"] - 0.05
        # a pressed shape keeps the body's volume (plastic flow keeps it): to a few %
        # of the voxels (the grid's staircase)
        counts = base._target_grid.sum(), base.body_grid().sum()
        assert abs(counts[0] - counts[1]) < 0.05 * counts[1]
    assert seen == set(base.config["targets"])


@pytest.mark.parametrize("kind", ["flat_0.7", "dent_0.3", "squeeze_0.6"])
def test_press_recipes_stay_above_the_table_and_end_above_the_body(kind):
    h, r, rd = 0.4, 0.2, 0.1
    points = press_recipe(kind, h, r, rd)
    assert np.all([p[2] >= rd for p, _ in points])  # the sphere never below the table
    assert points[0][0][2] > h + rd and points[-1][0][2] > h + rd
    assert sum(hold for _, hold in points) > 0


def test_the_scripted_press_reaches_its_target():
    """The press that made the target, replayed from the episode's start (its success
    rate over many episodes is measured by the bench; here two episodes)."""
    env = gym.make(SHAPE3D, targets=["squeeze_0.6", "dent_0.5"])
    for seed in (0, 1):
        obs, info = env.reset(seed=seed)
        start = info["iou"]
        policy = ScriptedPress(env)
        for _ in range(200):
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            if terminated or truncated:
                break
        assert terminated and info["is_success"] and info["iou"] > start


def test_zero_action_leaves_the_target_unreached():
    env = gym.make(SHAPE3D)
    obs, info = env.reset(seed=0)
    for _ in range(200):
        obs, reward, terminated, truncated, info = env.step(np.zeros(3, dtype=np.float32))
        if terminated or truncated:
            break
    assert truncated and not info["is_success"]


@pytest.mark.parametrize("kwargs,match", [
    ({"gravity": -1.0}, "gravity"),
    ({"drag": -0.5}, "drag"),
    ({"floor_friction": -1.0}, "floor_friction"),
    ({"surface_points": 0}, "surface_points"),
    ({"camera": "sideways"}, "camera"),
    ({"camera": {"eye": [0, 0]}}, "camera"),
])
def test_bad_3d_keywords_name_them(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make(PUSH3D, render_mode="rgb_array", **kwargs)


def test_shape3d_bad_target_names_the_keyword():
    with pytest.raises(ValueError, match="targets"):
        gym.make(SHAPE3D, targets=["cube_0.5"])


@pytest.mark.parametrize("env_id", [PUSH3D, SHAPE3D])
def test_depth_array_sees_the_table_and_the_body(env_id):
    env = gym.make(env_id, render_mode="depth_array", render_width=96, render_height=80)
    env.reset(seed=0)
    depth = env.render()
    assert depth.shape == (80, 96) and depth.dtype == np.float32
    finite = np.isfinite(depth)
    assert finite.mean() > 0.3  # the table fills much of the default view
    rgb = gym.make(env_id, render_mode="rgb_array", render_width=96, render_height=80)
    rgb.reset(seed=0)
    assert rgb.render().shape == (80, 96, 3)


def test_mouse_action_heads_for_the_table_point_under_the_mouse():
    env = gym.make(PUSH3D, render_mode="rgb_array")
    base = env.unwrapped
    env.reset(seed=0)
    renderer = base._renderer3d()
    goal = np.array([0.3, -0.2])
    pixels, _ = renderer.to_pixels(np.array([[goal[0], goal[1], 0.0]]))
    column, row = pixels[0]

    class Mouse:
        wheel = 0

        def mouse(self):
            return np.array([column, row])

    action = base.mouse_action(Mouse())
    heading = goal - base.world.manipulator_position[:2]
    np.testing.assert_allclose(action, np.clip(heading / (base._speed * base._dt), -1, 1),
                               atol=1e-9)


def test_a_turned_start_turns_each_elements_rotation_with_it():
    from gradelastic_env.envs.tabletop3d import _yaw_quaternions

    def matrix(q):
        w, x, y, z = q
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])

    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    yaw = 0.7
    c, s = np.cos(yaw), np.sin(yaw)
    turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    for before, after in zip(q, _yaw_quaternions(q, yaw)):
        np.testing.assert_allclose(matrix(after), turn @ matrix(before), atol=1e-12)


def test_element_budget_picks_a_3d_mesh_that_fits():
    env = gym.make(PUSH3D, element_budget=130)
    choice = env.unwrapped.mesh_choice
    assert choice.mesh.dim == 3 and choice.mesh.n_elements <= 130
    # the most accurate that fits: finer than the default ball 8 (56 elements)
    assert choice.size > 8
