"""Push-T pixels, rasterised in JAX (no host round trip, batched under vmap/jit).

Draws what gym-pusht's pygame renderer draws — white floor, light-grey walls, the green goal T,
the grey block T (lighter inside, 2 px darker border) and the blue agent disc (lighter inside) —
with y pointing down the image rows as in pygame, supersampled for anti-aliased edges.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.pusht import geometry

WORKSPACE = 512.0
# Colours of gym-pusht's renderer (pygame colour names; pymunk_override's light_color = 1.2x).
WHITE = (255.0, 255.0, 255.0)
WALL = (211.0, 211.0, 211.0)  # LightGray
GOAL = (144.0, 238.0, 144.0)  # LightGreen
BLOCK_EDGE = (119.0, 136.0, 153.0)  # LightSlateGray
BLOCK_FILL = (142.8, 163.2, 183.6)
AGENT_EDGE = (65.0, 105.0, 225.0)  # RoyalBlue
AGENT_FILL = (78.0, 126.0, 255.0)
AGENT_RADIUS = 15.0


def _inside_t(points: jax.Array, pose: jax.Array, margin: float) -> jax.Array:
    """points: [n, 2] world px; pose: [3] -> [n] bool, inside the T grown by `margin` px."""
    rot = geometry.rotation(pose[2])
    local = (points - pose[:2]) @ rot  # R^T p for row vectors
    b = jnp.asarray(geometry.RECT_BOUNDS)  # [2, 4]
    x, y = local[:, None, 0], local[:, None, 1]
    inside = (
        (x >= b[:, 0] - margin) & (x <= b[:, 1] + margin) & (y >= b[:, 2] - margin) & (y <= b[:, 3] + margin)
    )
    return jnp.any(inside, axis=1)


def render(agent_xy: jax.Array, block_pose: jax.Array, size: int = 96, supersample: int = 2,
           goal_pose: jax.Array | None = None) -> jax.Array:
    """agent_xy: [2], block_pose: [3] -> uint8 image [size, size, 3] (rows = y, cols = x)."""
    goal = jnp.asarray(geometry.GOAL_POSE if goal_pose is None else goal_pose, jnp.float32)
    n = size * supersample
    centres = (jnp.arange(n, dtype=jnp.float32) + 0.5) * (WORKSPACE / n)
    ys, xs = jnp.meshgrid(centres, centres, indexing="ij")
    pts = jnp.stack([xs.reshape(-1), ys.reshape(-1)], -1)  # [n*n, 2]

    img = jnp.broadcast_to(jnp.asarray(WHITE), pts.shape[:1] + (3,))

    def paint(img, mask, colour):
        return jnp.where(mask[:, None], jnp.asarray(colour), img)

    # pymunk segments from 5 to 506 of radius 2, drawn 4 px wide.
    in_wall = lambda v: ((v >= 3.0) & (v <= 7.0)) | ((v >= 504.0) & (v <= 508.0))
    span = lambda v: (v >= 3.0) & (v <= 508.0)
    x, y = pts[:, 0], pts[:, 1]
    img = paint(img, (in_wall(x) & span(y)) | (in_wall(y) & span(x)), WALL)
    img = paint(img, _inside_t(pts, goal, 0.0), GOAL)
    img = paint(img, _inside_t(pts, block_pose, 1.0), BLOCK_EDGE)
    img = paint(img, _inside_t(pts, block_pose, -1.0), BLOCK_FILL)
    dist = jnp.linalg.norm(pts - agent_xy, axis=-1)
    img = paint(img, dist <= AGENT_RADIUS, AGENT_EDGE)
    img = paint(img, dist <= AGENT_RADIUS - 4.0, AGENT_FILL)

    img = img.reshape(size, supersample, size, supersample, 3).mean(axis=(1, 3))
    return jnp.round(img).astype(jnp.uint8)
