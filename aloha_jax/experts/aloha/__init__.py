"""Scripted ALOHA experts, one module per task as `envs/aloha` is laid out: `base` (the plan,
its interpolation and the IK-driven expert every task's subclasses), `kinematics` (the arm's
chain), and `transfer_cube`, `insertion`, `transport_place`, `flip_handover`."""

from aloha_jax.experts.aloha.base import ScriptedAlohaExpert
from aloha_jax.experts.aloha.flip_handover import FlipHandoverExpert
from aloha_jax.experts.aloha.insertion import InsertionExpert
from aloha_jax.experts.aloha.transfer_cube import TransferCubeExpert
from aloha_jax.experts.aloha.transport_place import TransportPlaceExpert

__all__ = ["FlipHandoverExpert", "InsertionExpert", "ScriptedAlohaExpert", "TransferCubeExpert", "TransportPlaceExpert"]
