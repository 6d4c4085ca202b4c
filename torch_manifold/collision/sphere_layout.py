"""The collision model's robot spheres as the tensors its hot path reads (:class:`~.model.CollisionModel`'s buffers).

:func:`sphere_buffers` lays out the spheres of :func:`~.robot.build_robot_spheres` for one batched evaluation: the
matrix ``W`` that turns the joint frames carrying spheres into every sphere centre with one GEMM
(component-major ``(3 S, B)``), the radii, each link's anchor frame and offset, the self pairs' sphere indices and
radius sums, each sphere's anchor frame and local centre (the compiled clearance's inputs) and the lever arms and
joint rates of the motion bound (:mod:`.motion`).
"""
from __future__ import annotations

import numpy as np
import torch

from .motion import lever_arms, variable_rates
from .robot import RobotSpheres


def sphere_buffers(chain, geo: RobotSpheres, pairs: list[tuple[int, int]]) -> tuple[dict[str, torch.Tensor], bool]:
    """``(buffers by name, bounded)`` of the spheres ``geo`` on ``chain`` (a ``CompiledChain``) with the self link
    pairs ``pairs`` (indices into ``geo.link_names``), in the model's registration order; ``bounded``: whether the
    chain is revolute only, so segments can be certified free (:mod:`.motion`)."""
    dtype, device = chain.dtype, chain.lower.device
    out: dict[str, torch.Tensor] = {}
    S = len(geo.radii)
    used = sorted({int(a) for a in geo.anchors})  # joint frames that carry spheres
    slot = {a: k for k, a in enumerate(used)}
    # X[i, s] = sum_c F_anchor(s)[i, c] p_s[c]: X (3 S, B) = W (3 S, 16 K) @ [F_k^T for the K used frames]
    W = np.zeros((len(used), 3, S, 4, 4))
    for s in range(S):
        link = int(geo.sphere_link[s])
        p = geo.offsets[link] @ np.append(geo.centres[s], 1.0)  # centre in the anchor frame
        for i in range(3):
            W[slot[int(geo.anchors[link])], i, s, i] = p
    W = W.reshape(len(used), 3 * S, 16).transpose(1, 0, 2).reshape(3 * S, 16 * len(used))
    out["_W"] = torch.as_tensor(np.ascontiguousarray(W), dtype=dtype, device=device)
    out["_frames_used"] = torch.as_tensor(used, dtype=torch.long, device=device)
    out["radii"] = radii = torch.as_tensor(geo.radii, dtype=dtype, device=device)
    out["_link_anchor"] = torch.as_tensor(geo.anchors, dtype=torch.long, device=device)
    out["_link_offset"] = torch.as_tensor(geo.offsets, dtype=dtype, device=device)
    out["sphere_link"] = sphere_link = torch.as_tensor(geo.sphere_link, dtype=torch.long, device=device)
    si, sj = [], []
    for a, b in pairs:
        ia = torch.nonzero(sphere_link == a).flatten()
        ib = torch.nonzero(sphere_link == b).flatten()
        si.append(ia.repeat_interleave(len(ib)))
        sj.append(ib.repeat(len(ia)))
    empty = torch.zeros(0, dtype=torch.long, device=device)
    out["_self_i"] = self_i = torch.cat(si) if si else empty
    out["_self_j"] = self_j = torch.cat(sj) if sj else empty
    out["_self_rsum"] = radii[self_i] + radii[self_j]
    anchored = np.stack([geo.offsets[int(link)] @ np.append(c, 1.0)
                         for link, c in zip(geo.sphere_link, geo.centres)])  # centres in their anchor frames
    out["_sphere_anchor"] = torch.as_tensor(geo.anchors[geo.sphere_link], dtype=torch.long,
                                            device=device)  # (S,) joint frame of each sphere
    out["_sphere_local"] = torch.as_tensor(np.ascontiguousarray(anchored[:, :3]), dtype=dtype,
                                           device=device)  # (S, 3) centre in that frame
    levers = lever_arms(chain.spec, geo.anchors[geo.sphere_link], anchored[:, :3])
    out["_levers"] = torch.as_tensor(np.zeros((S, 0)) if levers is None else levers.T.copy(),
                                     dtype=dtype, device=device)  # (k, S)
    out["_rates"] = torch.as_tensor(variable_rates(chain.spec).T.copy(), dtype=dtype, device=device)  # (n, k)
    return out, levers is not None
