"""How much a straight joint-space segment can change the clearance: the bound that certifies segments free.

A point ``c`` carried by a frame after revolute joint ``j`` moves at ``|dc / dtheta_j| = |z_j x (c - o_j)| <=
|c - o_j|`` (``z_j``, ``o_j``: the joint's axis and origin), and ``|c - o_j|`` is at most ``rho_j(c)``, the
summed lengths of the constant offsets from joint ``j``'s origin to ``c`` (each joint origin to the next, then
the point in its frame): the triangle inequality along the chain, at every configuration. Along a straight
segment every ``theta_j`` changes at the constant rate ``|dtheta_j|``, so a sphere centre travels at most
``M_s = sum_j |dtheta_j| rho_{j,s}``. Each pair distance of a :class:`~torch_manifold.collision.CollisionModel`
(sphere-object, sphere-sphere) is 1-Lipschitz in each centre it involves, and so is the min over the pairs (and
the smooth min), hence along the segment the clearance moves by at most
``M = max(max_s M_s, max over self pairs of M_s + M_s')``. With clearances ``d_a``, ``d_b`` at the ends, every
point of the segment has clearance ``>= (d_a + d_b - M) / 2``: conservative advancement over the whole segment,
not a sampled check.

Prismatic joints make the offsets configuration-dependent; chains with one get no bound (dense checks only).
"""
from __future__ import annotations

import numpy as np
import torch

from ..kinematics.compiled import local_transform_terms
from ..kinematics.spec import ChainSpec


def lever_arms(spec: ChainSpec, anchors: np.ndarray, centres: np.ndarray) -> np.ndarray | None:
    """``rho (S, k)``: the bound on ``|dc_s / dtheta_j|`` for sphere centres ``centres (S, 3)`` given in their
    anchor frames ``anchors (S,)`` (indices of :meth:`CompiledChain.joint_frames`: 0 the base, ``j`` joint ``j``'s
    frame, ``k + 1`` the end link); None for a chain with a prismatic joint."""
    revolute = np.array([t == "revolute" for t in spec.joint_types], dtype=bool)
    if not revolute.all():
        return None
    _, _, origins, tail = local_transform_terms(spec, revolute)
    k = len(spec.joint_names)
    step = np.linalg.norm(origins[:, :3, 3], axis=1)  # step[i]: joint i + 1's origin from joint i's (1-based)
    after = np.concatenate((np.cumsum(step[::-1])[::-1], [0.0]))  # after[j] - after[a]: joint j's origin to a's
    rho = np.zeros((len(anchors), k))
    for s, (a, c) in enumerate(zip(anchors.tolist(), centres)):
        if a == 0:
            continue  # a base sphere does not move
        frame = min(a, k)
        local = c if a <= k else (tail @ np.append(c, 1.0))[:3]  # the centre in joint frame `frame`
        # joint j <= frame: its origin to frame `frame`'s origin, then to the centre
        rho[s, :frame] = after[1:frame + 1] - after[frame] + np.linalg.norm(local)
    return rho


def variable_rates(spec: ChainSpec) -> np.ndarray:
    """``(k, n)``: ``|dtheta| = |dq| @ rates.T`` for the chain's joint angles ``theta = multiplier q[variable] +
    offset``."""
    rates = np.zeros((len(spec.joint_names), spec.n))
    rates[np.arange(len(spec.joint_names)), spec.variable] = np.abs(spec.multiplier)
    return rates


def segment_bound(travel: torch.Tensor, world: bool, self_i: torch.Tensor, self_j: torch.Tensor) -> torch.Tensor:
    """``(B,)``: the most the clearance can change along each segment, from ``travel (B, S)``, the most each sphere
    centre moves (``|dq| @ variable_rates @ lever_arms``): the largest travel where there is a world to check
    (``world``), and the largest summed travel of a self pair ``self_i, self_j`` (sphere indices)."""
    bound = travel.new_zeros(travel.shape[0])
    if world:
        bound = travel.max(-1).values
    if self_i.shape[0]:
        bound = torch.maximum(bound, (travel[:, self_i] + travel[:, self_j]).max(-1).values)
    return bound
