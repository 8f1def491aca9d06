"""Push-T geometry in pure JAX: the T's shape, its keypoints, and exact goal coverage.

All lengths are gym-pusht pixels, angles radians; a pose is `[x, y, angle]` of the T's body
origin (the middle of the bar's bottom edge), as gym-pusht reports it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

# The T's two rectangles in body coordinates, corners in pymunk's order (counter-clockwise in a
# y-up frame). gym-pusht's keypoints are these 8 corners, bar first.
BAR = np.array([[-60.0, 0.0], [60.0, 0.0], [60.0, 30.0], [-60.0, 30.0]], np.float32)
STEM = np.array([[-15.0, 30.0], [15.0, 30.0], [15.0, 120.0], [-15.0, 120.0]], np.float32)
RECTS = np.stack([BAR, STEM])  # [2, 4, 2]
# Axis-aligned bounds [xmin, xmax, ymin, ymax] of the two rectangles (body frame).
RECT_BOUNDS = np.array([[-60.0, 60.0, 0.0, 30.0], [-15.0, 15.0, 30.0, 120.0]], np.float32)
T_AREA = float(120 * 30 + 30 * 90)  # 6300 px^2
# gym-pusht's centre of gravity: the plain mean of the two rectangles' centroids.
COG = np.array([0.0, 45.0], np.float32)
GOAL_POSE = np.array([256.0, 256.0, np.pi / 4], np.float32)

_MAX_VERTS = 8  # a rectangle clipped by four half-planes has at most 8 corners


def rotation(angle: jax.Array) -> jax.Array:
    """angle: [...] -> [..., 2, 2] rotation matrices."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.stack([jnp.stack([c, -s], -1), jnp.stack([s, c], -1)], -2)


def body_to_world(pose: jax.Array, points: jax.Array) -> jax.Array:
    """pose: [..., 3]; points: [n, 2] body coordinates -> [..., n, 2] world coordinates."""
    rot = rotation(pose[..., 2])
    return jnp.einsum("...ij,nj->...ni", rot, points) + pose[..., None, :2]


def keypoints(pose: jax.Array) -> jax.Array:
    """pose: [..., 3] -> [..., 8, 2]: the corners of bar and stem, gym-pusht's order."""
    return body_to_world(pose, jnp.asarray(RECTS.reshape(8, 2)))


# Diffusion Policy's Push-T keypoints (`pusht_lowdim`, its PushTKeypointsEnv), in the body frame:
# PymunkKeypointManager.create_from_pusht_env(n_block_kps=9, seed=0) draws the T at angle 0,
# takes the pixels of that drawing (the T grown by its 2 px outline), runs farthest-point
# sampling from a pixel chosen by numpy's default_rng(0) and adds U(0, 1) to each point. The
# result is fixed; these are its values (the released policies were trained on them).
DP_KEYPOINTS = np.array([
    [9.269786713763871, 90.04097352393619], [-60.983472364471474, -1.1867297607997276],
    [60.91275557727772, -1.3933642242328201], [-0.2705034390160016, 25.54362499146542],
    [-14.064927576212233, 122.81585355412153], [39.002738500170146, 32.857404276587566],
    [-39.966414424694534, 32.729655446429945], [-16.82434437939744, 62.86317892234989],
    [23.54146122024909, -1.7002881094626152]], np.float32)


def dp_keypoints(pose: jax.Array) -> jax.Array:
    """pose: [..., 3] -> [..., 9, 2]: Diffusion Policy's nine block keypoints in world pixels."""
    return body_to_world(pose, jnp.asarray(DP_KEYPOINTS))


def _clip(verts: jax.Array, count: jax.Array, axis: int, bound: float, sign: float):
    """Sutherland-Hodgman step: keeps the part of a convex polygon where sign*(v[axis]-bound) <= 0.

    verts: [8, 2] (first `count` valid, counter-clockwise) -> (verts [8, 2], count).
    Fixed sizes so that it vmaps; the compaction is a one-hot matmul, not a scatter.
    """
    idx = jnp.arange(_MAX_VERTS)
    valid = idx < count
    nxt = jnp.where(idx + 1 < count, idx + 1, 0)
    d = sign * (verts[:, axis] - bound)
    d_next = d[nxt]
    v_next = verts[nxt]
    inside = d <= 0
    inside_next = d_next <= 0
    denom = d - d_next
    t = jnp.where(jnp.abs(denom) > 0, d / jnp.where(jnp.abs(denom) > 0, denom, 1.0), 0.0)
    cross = verts + t[:, None] * (v_next - verts)
    # Interleave: vertex i (if inside), then the crossing on edge i (if the edge crosses).
    cand = jnp.stack([verts, cross], 1).reshape(2 * _MAX_VERTS, 2)
    keep = jnp.stack([valid & inside, valid & (inside != inside_next)], 1).reshape(-1)
    pos = jnp.cumsum(keep) - 1
    onehot = (pos[:, None] == idx[None, :]) & keep[:, None]  # [16, 8]
    out = jnp.einsum("ck,cd->kd", onehot.astype(verts.dtype), cand)
    return out, jnp.minimum(jnp.sum(keep), _MAX_VERTS)


def _polygon_area(verts: jax.Array, count: jax.Array) -> jax.Array:
    idx = jnp.arange(_MAX_VERTS)
    nxt = jnp.where(idx + 1 < count, idx + 1, 0)
    v_next = verts[nxt]
    cross = verts[:, 0] * v_next[:, 1] - verts[:, 1] * v_next[:, 0]
    return 0.5 * jnp.sum(jnp.where(idx < count, cross, 0.0))


def _rect_box_overlap(corners: jax.Array, bounds: jax.Array) -> jax.Array:
    """Area of a convex quad (corners [4, 2], counter-clockwise) inside an axis-aligned box."""
    verts = jnp.zeros((_MAX_VERTS, 2), corners.dtype).at[:4].set(corners)
    count = jnp.asarray(4)
    verts, count = _clip(verts, count, 0, bounds[0], -1.0)  # x >= xmin
    verts, count = _clip(verts, count, 0, bounds[1], 1.0)  # x <= xmax
    verts, count = _clip(verts, count, 1, bounds[2], -1.0)  # y >= ymin
    verts, count = _clip(verts, count, 1, bounds[3], 1.0)  # y <= ymax
    return _polygon_area(verts, count)


def relative_pose(pose: jax.Array, ref: jax.Array) -> jax.Array:
    """The pose [..., 3] expressed in the frame of `ref` [..., 3]."""
    rot_t = jnp.swapaxes(rotation(ref[..., 2]), -1, -2)
    xy = jnp.einsum("...ij,...j->...i", rot_t, pose[..., :2] - ref[..., :2])
    return jnp.concatenate([xy, (pose[..., 2] - ref[..., 2])[..., None]], -1)


def coverage(block_pose: jax.Array, goal_pose: jax.Array | None = None) -> jax.Array:
    """Fraction of the goal T covered by the block T: area(block ∩ goal) / area(goal).

    block_pose: [..., 3] (px, px, rad); goal_pose: [3] (default gym-pusht's (256, 256, pi/4)).
    Returns [...] in [0, 1]. Exact: each T is two disjoint rectangles, so the overlap is the sum
    of the four rectangle-rectangle overlaps; each is computed by clipping the block rectangle
    against the goal rectangle in the goal's frame (where the goal is axis-aligned, which also
    keeps float32 coordinates small).
    """
    block_pose = jnp.asarray(block_pose, jnp.float32)
    goal = jnp.asarray(GOAL_POSE if goal_pose is None else goal_pose, jnp.float32)
    batch_shape = block_pose.shape[:-1]
    rel = relative_pose(block_pose.reshape(-1, 3), goal)  # [b, 3]
    corners = body_to_world(rel, jnp.asarray(RECTS.reshape(8, 2))).reshape(-1, 2, 4, 2)
    bounds = jnp.asarray(RECT_BOUNDS)

    def one(c):  # c: [2, 4, 2] -> overlap of both block rects with both goal rects
        per_pair = jax.vmap(lambda quad: jax.vmap(lambda b: _rect_box_overlap(quad, b))(bounds))(c)
        return jnp.sum(per_pair)

    area = jax.vmap(one)(corners)
    return jnp.clip(area / T_AREA, 0.0, 1.0).reshape(batch_shape)
