"""The ALOHA robot's and scenes' constants (as ACT's `constants.py`): joint names, gripper
range, start pose, cameras, and where the 14-number action and joint observation keep their
joints."""

from __future__ import annotations

import os

import numpy as np

XML_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "xmls")
ARM_JOINTS = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
SIDES = ("left", "right")
GRIPPER_CLOSED, GRIPPER_OPEN = 0.01844, 0.05800  # ACT's PUPPET_GRIPPER_POSITION_{CLOSE,OPEN}
# ACT's START_ARM_POSE: per arm 6 joints, then the two finger positions.
START_ARM_POSE = np.array([0, -0.96, 1.16, 0, -0.3, 0, 0.02239, -0.02239] * 2, np.float32)
# Observation camera name -> camera of the model: ACT's top and angle views, gym-aloha's wrists.
CAMERAS = {"top": "top", "angle": "angle", "left_wrist": "left/wrist", "right_wrist": "right/wrist"}
PIXEL_OBS = ("pixels", "pixels_agent_pos")


def normalize_gripper(finger_pos):
    return (finger_pos - GRIPPER_CLOSED) / (GRIPPER_OPEN - GRIPPER_CLOSED)


def unnormalize_gripper(command):
    return GRIPPER_CLOSED + command * (GRIPPER_OPEN - GRIPPER_CLOSED)


# the 14-number action and joint observation, per arm 6 joints then the gripper: which are which
ARM_INDEX = (*range(6), *range(7, 13))
GRIPPER_INDEX = (6, 13)
