"""Bimanual ALOHA (two ViperX 300 arms) in MJX: what every ALOHA task shares.

Action [14]: per arm (left, then right) 6 absolute joint targets and one gripper command
normalised 0 = closed .. 1 = open (finger position 0.01844 .. 0.05800 m, both fingers
mirrored), as in ACT's `sim_env.py`. Observation (`obs_type="state"`) [14 + 14 + object]:
qpos (6 joints + normalised gripper position per arm), qvel (6 joints + normalised gripper
velocity per arm) and the task's object pose(s); `obs_type="qpos_object"` [14 + object] drops
the velocities, as ACT's policies see only joint positions: a state policy fed qvel learns a
high feedback gain on it (the light wrist and finger joints swing by ~1 rad/s from a 0.05 rad
target error), and its closed loop goes unstable within a few steps of leaving the demos.
Camera observations, named as gym-aloha names them: `obs_type="pixels"` gives {camera: uint8[H,
W, 3]}, `"pixels_agent_pos"` gives {"pixels": {camera: ...}, "agent_pos": qpos [14]}, for the
`cameras` of CAMERAS at `image_size` (H, W), rendered inside `step` / `reset` (envs.cameras).
50 Hz control: 10 physics steps of 2 ms.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import ml_collections
import mujoco
import numpy as np
from brax import math as brax_math
from mujoco import mjx

from envs.aloha.constants import (ARM_JOINTS, CAMERAS, GRIPPER_CLOSED, GRIPPER_OPEN, PIXEL_OBS, SIDES, START_ARM_POSE,
                                  XML_DIR, normalize_gripper, unnormalize_gripper)
from envs.base import Env, State, apply_overrides, contacts, nan_guard
from envs.cameras import Cameras

def footprint_inside(pos: jax.Array, quat: jax.Array, half, center: jax.Array, region_half) -> jax.Array:
    """Whether all eight corners of a box (centre pos [3], orientation quat [4] (w, x, y, z), half
    sizes `half` [3]), projected on the table, lie in the axis-aligned region center [2] +-
    region_half [2] -> bool."""
    corners = jnp.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * jnp.asarray(half)
    world = pos + corners @ brax_math.quat_to_3x3(quat).T
    return jnp.all(jnp.abs(world[:, :2] - center) <= jnp.asarray(region_half, jnp.float32))


def size_goal_region(spec: mujoco.MjSpec, task: str, goal_half, object_half, what: str) -> None:
    """Draws the scene's `goal_region` geom at the placement tolerance `goal_half` (two half sizes,
    m), so that cameras see what counts; a ValueError unless it is wider than the object's own
    half sizes `object_half` ([2+]) on both axes."""
    if len(goal_half) != 2 or not (goal_half[0] > object_half[0] and goal_half[1] > object_half[1]):
        raise ValueError(f"{task} goal_half {tuple(goal_half)}: expected two half sizes (m), larger than the "
                         f"{what}'s own, > ({object_half[0]:g}, {object_half[1]:g})")
    geom = spec.geom("goal_region")
    geom.size = [*goal_half, geom.size[2]]


def default_config(timestep: float = 0.002, n_substeps: int = 10) -> ml_collections.ConfigDict:
    """A task's physics step: `timestep` s x `n_substeps` per 20 ms control step (ACT's 2 ms x 10
    unless the task's class sets a coarser `physics`, measured as stable and as successful)."""
    config = ml_collections.ConfigDict()
    config.obs_type = "state"
    config.timestep = timestep  # physics step, s
    config.n_substeps = n_substeps  # physics steps per control step
    config.episode_length = 400  # steps per episode, applied by the rollout (or a brax EpisodeWrapper), not the task
    config.solver_iterations = 4
    config.ls_iterations = 8
    # Pixel observations (obs_type "pixels" / "pixels_agent_pos"): gym-aloha's camera and size.
    config.cameras = ("top",)
    config.image_size = (480, 640)  # (height, width)
    config.renderer = "auto"  # envs.cameras.BACKENDS
    # The finger pads press on the table as in ACT's and gym-aloha's scenes, where every geom
    # collides; without it the insertion grasp sinks its pads 11 mm into the table and holds the
    # peg higher than a gym-aloha replay does. False: the scenes of results measured before.
    config.pad_table_contact = True
    config.lock()
    return config


class AlohaEnv(Env):
    """Base of the ALOHA tasks. Subclasses set `xml`, `object_joints`, and define
    `sample_object_qpos(rng)` and `stage(data)` (the ACT reward stage, 0..max_reward)."""

    xml: str = ""
    object_joints: tuple[str, ...] = ()
    obs_types = ("state", "qpos_object") + PIXEL_OBS
    draw_camera = "angle"  # ACT's angle view, for videos
    max_reward: int = 4
    success_within = (300,)  # gym-aloha registers its ALOHA tasks with 300 steps; ACT runs 400
    # (timestep s, substeps) per 20 ms control step: ACT's 2 ms x 10 by default. A task may set
    # a coarser step only where the experts were measured as successful with it on 1000 resets
    # (benchmarks/RESULTS.md, "ALOHA experts with a coarser physics step").
    physics: tuple[float, int] = (0.002, 10)

    def __init__(self, **overrides):
        config = apply_overrides(self.default_config(), overrides, type(self).__name__)
        super().__init__(config, self._load_model(config))
        m = self.mj_model
        jnt = m.joint
        self._arm_qpos = np.array([jnt(f"{s}/{j}").qposadr[0] for s in SIDES for j in ARM_JOINTS]).reshape(2, 6)
        self._arm_qvel = np.array([jnt(f"{s}/{j}").dofadr[0] for s in SIDES for j in ARM_JOINTS]).reshape(2, 6)
        self._finger_qpos = np.array([jnt(f"{s}/left_finger").qposadr[0] for s in SIDES])
        self._finger_qvel = np.array([jnt(f"{s}/left_finger").dofadr[0] for s in SIDES])
        self._robot_qpos = np.concatenate([
            [jnt(f"{s}/{j}").qposadr[0] for j in ARM_JOINTS + ("left_finger", "right_finger")] for s in SIDES])
        self._object_qpos = np.concatenate([
            np.arange(jnt(j).qposadr[0], jnt(j).qposadr[0] + 7) for j in self.object_joints]) \
            if self.object_joints else np.zeros(0, int)
        # Actuators in ACT's order: per arm 6 joints, left finger, right finger.
        names = [m.actuator(i).name for i in range(m.nu)]
        self._act_order = np.array([names.index(f"{s}/{j}") for s in SIDES
                                    for j in ARM_JOINTS + ("left_finger", "right_finger")])
        self._geom = lambda name: m.geom(name).id
        # Which geoms each contact slot belongs to is fixed by the model (a block of slots per
        # explicit pair); it is read once here. Jitted, XLA keeps only those index arrays, so
        # this compiles in well under a second.
        layout = jax.jit(lambda d: contacts(mjx.collision(self.mjx_model, d))[:2])
        here = jax.local_devices()[0]  # MJX's default device may be another process's
        self._contact_geoms = tuple(np.asarray(x) for x in layout(mjx.make_data(self.mjx_model, device=here)))
        self._cameras = self._make_cameras() if self.config.obs_type in PIXEL_OBS else None

    def _load_model(self, config) -> mujoco.MjModel:
        """The task's scene; with `pad_table_contact`, a pair per finger pad and the table, with
        the settings of the task's own pairs."""
        spec = mujoco.MjSpec.from_file(os.path.join(XML_DIR, self.xml))
        if config.pad_table_contact:
            like = spec.pairs[0]
            for side in SIDES:
                for pad in ("left_pad", "right_pad"):
                    spec.add_pair(geomname1=f"{side}/{pad}", geomname2="table", condim=like.condim,
                                  friction=like.friction, solref=like.solref, solimp=like.solimp)
        self._edit_spec(spec, config)
        return spec.compile()

    def _edit_spec(self, spec: mujoco.MjSpec, config) -> None:
        """A task's own changes of its scene from its config (none by default)."""

    def _translation_dofs(self, joint: str) -> np.ndarray:
        """[3] the velocity indices of a free joint's translation (its first three dofs)."""
        j = self.mj_model.joint(joint)
        return np.arange(j.dofadr[0], j.dofadr[0] + 3)

    def _make_cameras(self) -> Cameras:
        names = tuple(self.config.cameras)
        bad = [c for c in names if c not in CAMERAS]
        if not names or bad:
            raise ValueError(f"cameras: unknown {bad or '(none given)'}; valid: {list(CAMERAS)}")
        if len(names) != len(set(names)):
            raise ValueError(f"cameras: {list(names)} names a camera twice")
        return Cameras(self.mj_model, [CAMERAS[c] for c in names], tuple(self.config.image_size),
                       backend=self.config.renderer)

    @classmethod
    def default_config(cls) -> ml_collections.ConfigDict:
        return default_config(*cls.physics)

    @property
    def action_size(self) -> int:
        return 14

    @property
    def action_low(self):
        lo = [self.mj_model.actuator(f"{s}/{j}").ctrlrange[0] for s in SIDES for j in ARM_JOINTS]
        return jnp.asarray(np.insert(np.array(lo).reshape(2, 6), 6, 0.0, axis=1).reshape(-1), jnp.float32)

    @property
    def action_high(self):
        hi = [self.mj_model.actuator(f"{s}/{j}").ctrlrange[1] for s in SIDES for j in ARM_JOINTS]
        return jnp.asarray(np.insert(np.array(hi).reshape(2, 6), 6, 1.0, axis=1).reshape(-1), jnp.float32)

    # ---- action and observation mapping ---------------------------------------------------

    def ctrl_from_action(self, action: jax.Array) -> jax.Array:
        """action [14] (ACT layout) -> ctrl [nu] (actuator order of the model)."""
        per_arm = action.reshape(2, 7)
        finger = unnormalize_gripper(per_arm[:, 6])
        full = jnp.concatenate([per_arm[:, :6], finger[:, None], -finger[:, None]], axis=1).reshape(-1)
        return jnp.zeros(self.mj_model.nu).at[self._act_order].set(full)

    def robot_qpos(self, data: mjx.Data) -> jax.Array:
        """[14]: per arm 6 joint angles + normalised gripper position."""
        q = data.qpos[self._arm_qpos]
        g = normalize_gripper(data.qpos[self._finger_qpos])
        return jnp.concatenate([q, g[:, None]], axis=1).reshape(-1)

    def robot_qvel(self, data: mjx.Data) -> jax.Array:
        v = data.qvel[self._arm_qvel]
        g = data.qvel[self._finger_qvel] / (GRIPPER_OPEN - GRIPPER_CLOSED)
        return jnp.concatenate([v, g[:, None]], axis=1).reshape(-1)

    def object_state(self, data: mjx.Data) -> jax.Array:
        return data.qpos[self._object_qpos]

    def state_vector(self, data: mjx.Data) -> jax.Array:
        """[nq]: the full qpos, enough to replay or re-render a step."""
        return data.qpos

    def _obs(self, data: mjx.Data):
        if self._cameras is not None:
            images = self._cameras(data)
            pixels = {c: images[CAMERAS[c]] for c in self.config.cameras}
            if self.config.obs_type == "pixels":
                return pixels
            return {"pixels": pixels, "agent_pos": self.robot_qpos(data).astype(jnp.float32)}
        return self._state_obs(data)

    def _state_obs(self, data: mjx.Data) -> jax.Array:
        """obs_type "state" or "qpos_object": [14 + 14 + object] or [14 + object] float32."""
        if self.config.obs_type == "qpos_object":
            return jnp.concatenate([self.robot_qpos(data), self.object_state(data)]).astype(jnp.float32)
        return jnp.concatenate([self.robot_qpos(data), self.robot_qvel(data), self.object_state(data)]).astype(jnp.float32)

    # ---- contacts -------------------------------------------------------------------------

    def touching(self, data: mjx.Data, geom_a: str, geom_b: str) -> jax.Array:
        """Whether geoms a and b are in contact (a penetrating contact of their pair)."""
        a, b = self._geom(geom_a), self._geom(geom_b)
        g1, g2 = self._contact_geoms
        mask = ((g1 == a) & (g2 == b)) | ((g1 == b) & (g2 == a))
        if not mask.any():
            raise ValueError(f"no contact pair between {geom_a!r} and {geom_b!r} in {self.xml}")
        return jnp.any(jnp.where(jnp.asarray(mask), contacts(data)[2] < 0, False))

    # ---- the contract ---------------------------------------------------------------------

    def sample_object_qpos(self, rng: jax.Array) -> jax.Array:
        raise NotImplementedError

    def stage(self, data: mjx.Data) -> jax.Array:
        raise NotImplementedError

    def reset(self, rng: jax.Array) -> State:
        rng, k = jax.random.split(rng)
        return self.reset_to(rng, self.sample_object_qpos(k))

    @property
    def init_state_size(self) -> int:
        """Length of what `reset_to` takes: the objects' qpos (+ task extras, e.g. a goal)."""
        return len(self._object_qpos)

    def _place(self, data: mjx.Data, init_state: jax.Array) -> mjx.Data:
        """Puts the objects (and task extras) where `init_state` says."""
        return data.replace(qpos=data.qpos.at[self._object_qpos].set(init_state[: len(self._object_qpos)]))

    def perturb_init(self, init_state: jax.Array, dxy: jax.Array, dyaw: jax.Array) -> jax.Array:
        """Every object moved by dxy [2] m and turned by dyaw rad about the world z axis (task
        extras such as a goal stay); for `envs.noise.InitPerturbation`."""
        from brax import math

        out = init_state
        qz = math.quat_rot_axis(jnp.array([0.0, 0.0, 1.0]), dyaw)
        for j in range(len(self._object_qpos) // 7):
            rotated = math.quat_mul(qz, init_state[7 * j + 3:7 * j + 7])  # world-frame yaw, then the object's own
            out = out.at[7 * j:7 * j + 2].add(dxy).at[7 * j + 3:7 * j + 7].set(rotated)
        return out

    def reset_to(self, rng: jax.Array, init_state: jax.Array) -> State:
        """Starts with both arms at START_ARM_POSE and the objects at `init_state` (per object
        [x, y, z, qw, qx, qy, qz], then any task extras)."""
        init_state = jnp.asarray(init_state, jnp.float32)
        if init_state.shape != (self.init_state_size,):
            raise ValueError(f"{type(self).__name__}.reset_to expects object qpos of shape "
                             f"({self.init_state_size},), got {init_state.shape}")
        data = mjx.make_data(self.mjx_model)
        data = data.replace(qpos=data.qpos.at[self._robot_qpos].set(jnp.asarray(START_ARM_POSE)))
        data = self._place(data, init_state)
        ctrl = jnp.zeros(self.mj_model.nu).at[self._act_order].set(jnp.asarray(START_ARM_POSE))
        data = mjx.forward(self.mjx_model, data.replace(ctrl=ctrl))
        info = {"rng": rng, "init_state": init_state, "max_stage": jnp.zeros((), jnp.float32),
                **self._episode_info(rng)}
        return self._finish(data, info, jnp.zeros((), bool))

    def _episode_info(self, rng: jax.Array) -> dict:
        """A task's own per-episode bookkeeping, drawn at reset from the reset's key (e.g. when
        and how a disturbance strikes); none by default."""
        del rng
        return {}

    def _disturb(self, data: mjx.Data, info: dict) -> tuple[mjx.Data, dict]:
        """A task's disturbances before each control step, from the episode so far (`info`:
        `max_stage` and the task's own entries): (data, info) unchanged by default."""
        return data, info

    def _finish(self, data, info, is_nan) -> State:
        stage = jnp.where(is_nan, 0.0, self.stage(data).astype(jnp.float32))
        max_stage = jnp.maximum(info["max_stage"], stage)
        info = dict(info, max_stage=max_stage)
        success = (stage >= self.max_reward) & ~is_nan
        metrics = {"success": success.astype(jnp.float32), "stage": stage,
                   "max_reward": max_stage, "nan": is_nan.astype(jnp.float32)}
        # ACT's episodes run their full length; only a physics failure ends one early.
        return State(data=data, obs=self._obs(data), reward=stage,
                     done=is_nan.astype(jnp.float32), metrics=metrics, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        action = jnp.asarray(action, jnp.float32)
        if action.shape != (14,):
            raise ValueError(f"ALOHA action must have shape (14,) (per arm 6 joints + gripper), got {action.shape}")
        data, info = self._disturb(state.data, state.info)
        data = data.replace(ctrl=self.ctrl_from_action(action))

        def substep(d, _):
            return mjx.step(self.mjx_model, d), None

        new, _ = jax.lax.scan(substep, data, None, length=self.n_substeps)
        new, is_nan = nan_guard(state.data, new)
        return self._finish(new, info, is_nan | (state.metrics["nan"] > 0))
