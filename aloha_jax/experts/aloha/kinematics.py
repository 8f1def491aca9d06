"""Forward and inverse kinematics of one ViperX arm, read off the MuJoCo model, in pure JAX.

The chain (fixed link offsets and one hinge per link) is taken from `env.mj_model`, so it is the
simulated arm exactly; FK is a handful of 4x4 products and the Jacobian comes from `jax.jacfwd`,
which is far cheaper than a full `mjx.kinematics` pass and batches under vmap.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from envs.aloha.constants import ARM_JOINTS

TOOL_OFFSET = np.array([0.1317, 0.0, 0.0], np.float32)  # site "tool": between the finger pads


def _quat_to_mat(q):
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, np.float64))
    return m.reshape(3, 3)


class ArmKinematics:
    """FK/IK of the arm `side` ("left" or "right") of an ALOHA env."""

    def __init__(self, mj_model: mujoco.MjModel, side: str):
        m = mj_model
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        first = m.joint(f"{side}/{ARM_JOINTS[0]}")
        parent = m.body_parentid[first.bodyid[0]]
        self.base_pos = d.xpos[parent].astype(np.float32)
        self.base_rot = d.xmat[parent].reshape(3, 3).astype(np.float32)
        links = []
        for name in ARM_JOINTS:
            j = m.joint(f"{side}/{name}")
            b = j.bodyid[0]
            links.append((m.body_pos[b].astype(np.float32), _quat_to_mat(m.body_quat[b]).astype(np.float32),
                          m.jnt_axis[j.id].astype(np.float32)))
        self.links = links
        self.lower = np.array([m.joint(f"{side}/{n}").range[0] for n in ARM_JOINTS], np.float32)
        self.upper = np.array([m.joint(f"{side}/{n}").range[1] for n in ARM_JOINTS], np.float32)

    def fk(self, q: jax.Array) -> tuple[jax.Array, jax.Array]:
        """q [6] -> (tool position [3], gripper-link rotation [3, 3]) in world coordinates."""
        from brax import math  # here, not at import: brax imports mujoco-mjx, which envs.base imports quietly

        pos, rot = jnp.asarray(self.base_pos), jnp.asarray(self.base_rot)
        for i, (p, r, axis) in enumerate(self.links):
            pos = pos + rot @ p
            rot = rot @ r @ math.quat_to_3x3(math.quat_rot_axis(jnp.asarray(axis), q[i]))
        return pos + rot @ jnp.asarray(TOOL_OFFSET), rot

    def ik(self, q0: jax.Array, target_pos: jax.Array, target_rot: jax.Array, iters: int = 8,
           damping: float = 1e-3, rot_weight: float = 0.3, posture=None, posture_weight=None) -> jax.Array:
        """Damped least squares from q0 [6] towards the tool pose (target_pos [3], target_rot [3, 3]).

        posture [6] and posture_weight [6] (optional): extra residual rows weight * (posture - q),
        which keep the solution on the branch near `posture` where the pose alone has two (the
        wrist's (roll, pitch, rotate) and (roll - pi, -pitch, rotate + pi) give the same
        orientation, and the second sits at the roll / rotate joint limits)."""

        def residual(q):
            pos, rot = self.fk(q)
            # Rotation error as half the sum of column cross products (small-angle axis).
            rot_err = 0.5 * jnp.sum(jnp.cross(rot.T, target_rot.T), axis=0)
            rows = [target_pos - pos, rot_weight * rot_err]
            if posture_weight is not None:
                rows.append(jnp.asarray(posture_weight) * (jnp.asarray(posture) - q))
            return jnp.concatenate(rows)

        def step(q, _):
            r = residual(q)
            jac = -jax.jacfwd(residual)(q)  # d(pose)/dq
            dq = jnp.linalg.solve(jac.T @ jac + damping * jnp.eye(6), jac.T @ r)
            q = jnp.clip(q + dq, self.lower, self.upper)
            return q, None

        q, _ = jax.lax.scan(step, q0, None, length=iters)
        return q
