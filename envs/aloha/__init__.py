"""Bimanual ALOHA tasks (ACT's simulation benchmark) in MJX."""

from envs.aloha.base import AlohaEnv
from envs.aloha.constants import START_ARM_POSE
from envs.aloha.flip_handover import FlipHandover
from envs.aloha.insertion import Insertion
from envs.aloha.transfer_cube import TransferCube
from envs.aloha.transport_place import TransportPlace

__all__ = ["START_ARM_POSE", "AlohaEnv", "FlipHandover", "Insertion", "TransferCube", "TransportPlace"]
