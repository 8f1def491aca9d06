"""Coverage and keypoints against shapely / gym-pusht's own code."""

import jax
import jax.numpy as jnp
import numpy as np
from shapely.geometry import Polygon
from shapely.ops import unary_union

from envs.pusht import GOAL_POSE, coverage, geometry, keypoints


def _shapely_t(pose):
    c, s = np.cos(pose[2]), np.sin(pose[2])
    rot = np.array([[c, -s], [s, c]])
    return unary_union([Polygon(r @ rot.T + pose[:2]) for r in geometry.RECTS.astype(np.float64)])


def _shapely_coverage(poses):
    goal = _shapely_t(GOAL_POSE.astype(np.float64))
    return np.array([goal.intersection(_shapely_t(p)).area / goal.area for p in poses])


def test_coverage_matches_shapely_on_random_poses():
    rng = np.random.default_rng(0)
    poses = np.concatenate([
        rng.uniform([100, 100, -np.pi], [412, 412, np.pi], (600, 3)),  # anywhere
        GOAL_POSE[None] + rng.normal(0, [4, 4, 0.08], (300, 3)),  # near success
        rng.uniform([0, 0, -10], [512, 512, 10], (100, 3)),  # angles beyond +-pi
        GOAL_POSE[None].astype(np.float64),  # exactly on the goal: coincident edges
        [[256, 256, np.pi / 4 + np.pi / 2], [256 + 90, 256 - 90, np.pi / 4], [0, 0, 0]],
    ])
    ours = np.asarray(jax.jit(coverage)(jnp.asarray(poses, jnp.float32)))
    ref = _shapely_coverage(poses)
    assert 0.1 < np.mean(ref > 0) < 1.0  # the sample has overlapping and disjoint poses
    np.testing.assert_allclose(ours, ref, atol=1e-4, rtol=0)
    assert abs(ours[1000] - 1.0) < 1e-5


def test_coverage_is_batched_over_leading_axes():
    poses = jnp.tile(jnp.asarray(GOAL_POSE), (2, 3, 1))
    assert coverage(poses).shape == (2, 3)
    assert coverage(jnp.asarray(GOAL_POSE)).shape == ()


def test_keypoints_match_gym_pusht():
    import warnings

    warnings.filterwarnings("ignore")
    import pymunk
    from gym_pusht.envs.pusht import PushTEnv

    for pose in [(256, 300, 0.0), (120.5, 333.0, 2.1), (400, 100, -1.3)]:
        body, shapes = PushTEnv.add_tee(pymunk.Space(), pose[:2], pose[2])
        ref = PushTEnv.get_keypoints(shapes)
        np.testing.assert_allclose(keypoints(jnp.asarray(pose, jnp.float32)), ref, atol=1e-3)


def test_dp_keypoints_are_diffusion_policys_and_move_with_the_block():
    """Rebuilt as Diffusion Policy's PymunkKeypointManager makes them (gym-pusht carries the same
    T and drawing code): the T drawn at (256, 300), angle 0, with its outline; farthest-point
    sampling over the drawn pixels from numpy's default_rng(0); plus U(0, 1). Then the env's
    dp_keypoints observation is those points carried by the block's pose, and the agent."""
    import os
    import warnings

    warnings.filterwarnings("ignore")
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    import pygame
    import pymunk
    from gym_pusht.envs import pymunk_override
    from gym_pusht.envs.pusht import PushTEnv

    import envs

    space = pymunk.Space()
    PushTEnv.add_tee(space, (256, 300), 0)
    screen = pygame.Surface((512, 512))
    screen.fill((255, 255, 255))
    space.debug_draw(pymunk_override.DrawOptions(screen))
    ys, xs = np.nonzero((pygame.surfarray.array3d(screen).transpose(1, 0, 2) != 255).any(-1))
    pts = np.stack([xs - 256.0, ys - 300.0], -1)
    rng = np.random.default_rng(0)
    chosen = [rng.choice(len(pts))]
    dist = np.linalg.norm(pts - pts[chosen[0]], axis=-1)
    for _ in range(8):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(pts - pts[chosen[-1]], axis=-1))
    rebuilt = pts[chosen] + rng.uniform(0, 1, (9, 2))
    np.testing.assert_allclose(geometry.DP_KEYPOINTS, rebuilt, atol=1e-5)

    env = envs.load("pusht", obs_type="dp_keypoints")
    assert env.observation_size == 20
    state = jax.jit(env.reset)(jax.random.PRNGKey(3))
    pose, agent = np.asarray(env.block_pose(state.data)), np.asarray(env.agent_pos(state.data))
    c, s = np.cos(pose[2]), np.sin(pose[2])
    world = geometry.DP_KEYPOINTS @ np.array([[c, -s], [s, c]]).T + pose[:2]
    np.testing.assert_allclose(np.asarray(state.obs), np.concatenate([world.ravel(), agent]), atol=1e-3)
