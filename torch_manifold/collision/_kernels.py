"""Distance kernels of the hot path, in a component-major layout: points are ``X (3, S, B)``.

Every elementwise op then runs over long contiguous rows of ``B`` configurations (SIMD-friendly), and
minima over spheres and objects reduce outer dimensions. The same SDFs as :mod:`.shapes` (which keeps
the point-major ``(..., 3)`` forms for users); the tests check both against each other and Drake.
"""
from __future__ import annotations

import torch

Tensor = torch.Tensor

EPS = 1e-12
"""Norms are ``sqrt(s + EPS^2) - EPS``: exact to 1e-12 m, never above the true value, and with a zero (not NaN)
gradient where the vector vanishes (a sphere centre inside a box, coincident centres)."""
_EPS2 = EPS * EPS


def _norm(s: Tensor) -> Tensor:
    return torch.sqrt(s + _EPS2) - EPS


def _rows(X: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    return X[0].unsqueeze(0), X[1].unsqueeze(0), X[2].unsqueeze(0)  # (1, S, B) each


def sphere_rows(X: Tensor, centres: Tensor, rsum: Tensor) -> Tensor:
    """``|x - c_o| - (r_o + rho_s)`` -> ``(O, S, B)``; ``rsum (O, S)`` holds ``r_o + rho_s``."""
    x, y, z = _rows(X)
    c = centres.view(-1, 3, 1, 1)
    dx, dy, dz = x - c[:, 0], y - c[:, 1], z - c[:, 2]
    return _norm(dx * dx + dy * dy + dz * dz) - rsum.unsqueeze(-1)


def box_rows(X: Tensor, centres: Tensor, rotations: Tensor, half: Tensor, rho: Tensor) -> Tensor:
    """Exact box SDF minus ``rho_s`` -> ``(O, S, B)`` (box frame coordinates by one GEMM)."""
    _, S, B = X.shape
    O = centres.shape[0]
    Rt = rotations.transpose(1, 2).reshape(O * 3, 3)  # rows: box axes in world coordinates
    offset = (rotations.transpose(1, 2) @ centres.unsqueeze(-1)).reshape(O * 3, 1)
    p = torch.addmm(-offset, Rt, X.reshape(3, S * B)).view(O, 3, S, B)
    e = p.abs() - half.view(O, 3, 1, 1)
    ex, ey, ez = e.unbind(1)
    ox, oy, oz = ex.clamp_min(0.0), ey.clamp_min(0.0), ez.clamp_min(0.0)
    outside = _norm(ox * ox + oy * oy + oz * oz)
    inside = torch.maximum(torch.maximum(ex, ey), ez).clamp_max(0.0)
    return outside + inside - rho.view(1, S, 1)


def capsule_rows(X: Tensor, a: Tensor, d: Tensor, rsum: Tensor) -> Tensor:
    """Segment distance minus ``r_o + rho_s`` -> ``(O, S, B)``."""
    x, y, z = _rows(X)
    a4, d4 = a.view(-1, 3, 1, 1), d.view(-1, 3, 1, 1)
    vx, vy, vz = x - a4[:, 0], y - a4[:, 1], z - a4[:, 2]
    dd = (d * d).sum(-1).clamp_min(1e-300).view(-1, 1, 1)
    t = ((vx * d4[:, 0] + vy * d4[:, 1] + vz * d4[:, 2]) / dd).clamp(0.0, 1.0)
    wx, wy, wz = vx - t * d4[:, 0], vy - t * d4[:, 1], vz - t * d4[:, 2]
    return _norm(wx * wx + wy * wy + wz * wz) - rsum.unsqueeze(-1)


def self_rows(X: Tensor, i: Tensor, j: Tensor, rsum: Tensor) -> Tensor:
    """``|x_i - x_j| - (rho_i + rho_j)`` for sphere pairs ``(i, j)`` -> ``(P, B)``."""
    A, C = X.index_select(1, i), X.index_select(1, j)  # (3, P, B)
    d = A - C
    dx, dy, dz = d.unbind(0)
    return _norm(dx * dx + dy * dy + dz * dz) - rsum.unsqueeze(-1)


# ------------------------------------------------------------------------------ min pass (no autograd)
# The full pass over every pair runs under no_grad, in place, in few large buffers, and returns the same
# values as the *_rows kernels. When a gradient is wanted only the closest pair of each configuration is
# evaluated again with autograd (`*_pair` below): the hard min's gradient is that pair's gradient.


@torch.no_grad()
def sphere_min(X: Tensor, centres: Tensor, rsum: Tensor) -> tuple[Tensor, Tensor]:
    """Min over (object, sphere) of ``|x - c| - rsum`` -> values, row indices ``o * S + s``, each ``(B,)``."""
    B = X.shape[-1]
    c = centres.unsqueeze(-1).unsqueeze(-1)  # (O, 3, 1, 1)
    d = torch.sub(X[0], c[:, 0])
    d.mul_(d)
    t = torch.sub(X[1], c[:, 1])
    d.addcmul_(t, t)
    torch.sub(X[2], c[:, 2], out=t)
    d.addcmul_(t, t)
    d.add_(_EPS2).sqrt_().sub_(rsum.unsqueeze(-1) + EPS)
    return d.view(-1, B).min(0)


@torch.no_grad()
def box_min(X: Tensor, centres: Tensor, rotations: Tensor, half: Tensor, rho: Tensor) -> tuple[Tensor, Tensor]:
    """Min over (box, sphere) of the exact box SDF minus ``rho_s`` -> values, rows ``o * S + s``."""
    _, S, B = X.shape
    O = centres.shape[0]
    Rt = rotations.transpose(1, 2)
    offset = (Rt @ centres.unsqueeze(-1)).reshape(O * 3, 1)
    e = torch.addmm(-offset, Rt.reshape(O * 3, 3), X.reshape(3, -1)).view(O, 3, S, B)
    e.abs_().sub_(half.view(O, 3, 1, 1))
    inside = e.amax(1).clamp_max_(0.0)
    e.clamp_min_(0.0).mul_(e)
    out = e.sum(1).add_(_EPS2).sqrt_().add_(inside).sub_(rho.view(1, S, 1) + EPS)
    return out.view(-1, B).min(0)


@torch.no_grad()
def capsule_min(X: Tensor, a: Tensor, d: Tensor, rsum: Tensor) -> tuple[Tensor, Tensor]:
    """Min over (capsule, sphere) of the segment distance minus ``rsum`` -> values, rows ``o * S + s``."""
    B = X.shape[-1]
    a4, d4 = a.view(-1, 3, 1, 1), d.view(-1, 3, 1, 1)
    v = [torch.sub(X[k], a4[:, k]) for k in range(3)]  # (O, S, B) each
    t = v[0] * d4[:, 0]
    t.addcmul_(v[1], d4[:, 1]).addcmul_(v[2], d4[:, 2])
    t.div_((d * d).sum(-1).clamp_min(1e-300).view(-1, 1, 1)).clamp_(0.0, 1.0)
    for k in range(3):
        v[k].addcmul_(t, d4[:, k], value=-1.0)
    w = v[0].mul_(v[0])
    w.addcmul_(v[1], v[1]).addcmul_(v[2], v[2]).add_(_EPS2).sqrt_().sub_(rsum.unsqueeze(-1) + EPS)
    return w.view(-1, B).min(0)


@torch.no_grad()
def self_min(X: Tensor, i: Tensor, j: Tensor, rsum: Tensor) -> tuple[Tensor, Tensor]:
    """Min over sphere pairs of ``|x_i - x_j| - rsum`` -> values, pair indices ``(B,)``."""
    d = X.index_select(1, i).sub_(X.index_select(1, j))
    d.mul_(d)
    s = d.sum(0).add_(_EPS2).sqrt_().sub_(rsum.unsqueeze(-1) + EPS)
    return s.min(0)


# ------------------------------------------------------------------------------ one pair per configuration
def sphere_pair(x: Tensor, c: Tensor, rsum: Tensor) -> Tensor:
    """``|x - c| - rsum`` for rows ``x, c: (B, 3)``, ``rsum: (B,)``."""
    d = x - c
    return _norm((d * d).sum(-1)) - rsum


def box_pair(x: Tensor, c: Tensor, R: Tensor, half: Tensor, rho: Tensor) -> Tensor:
    """Exact box SDF minus ``rho`` for rows ``x, c: (B, 3)``, ``R: (B, 3, 3)``, ``half: (B, 3)``."""
    p = ((x - c).unsqueeze(-2) @ R).squeeze(-2)  # R^T (x - c) as a row
    e = p.abs() - half
    o = e.clamp_min(0.0)
    return _norm((o * o).sum(-1)) + e.amax(-1).clamp_max(0.0) - rho


def capsule_pair(x: Tensor, a: Tensor, d: Tensor, rsum: Tensor) -> Tensor:
    """Segment distance minus ``rsum`` for rows ``x, a, d: (B, 3)``."""
    v = x - a
    t = ((v * d).sum(-1) / (d * d).sum(-1).clamp_min(1e-300)).clamp(0.0, 1.0)
    w = v - t.unsqueeze(-1) * d
    return _norm((w * w).sum(-1)) - rsum


# ------------------------------------------------------------------------------ the packed world
def world_rows(buf: dict[str, Tensor], X: Tensor) -> Tensor:
    """Signed distances ``(E, S, B)`` of the spheres ``X (3, S, B)`` to every packed obstacle element (autograd).

    ``buf``: the model's buffers (``radii`` and the ``_ob_*`` packed world, see :func:`.shapes.pack_obstacles`).
    """
    parts = []
    if buf["_ob_sphere_r"].shape[0]:
        parts.append(sphere_rows(X, buf["_ob_sphere_c"], buf["_ob_sphere_rsum"]))
    if buf["_ob_box_h"].shape[0]:
        parts.append(box_rows(X, buf["_ob_box_c"], buf["_ob_box_R"], buf["_ob_box_h"], buf["radii"]))
    if buf["_ob_capsule_r"].shape[0]:
        parts.append(capsule_rows(X, buf["_ob_capsule_a"], buf["_ob_capsule_d"], buf["_ob_capsule_rsum"]))
    return parts[0] if len(parts) == 1 else torch.cat(parts, 0)

def closest_world(buf: dict[str, Tensor], X: Tensor) -> tuple[Tensor, Tensor]:
    """Distance and row ``element * S + sphere`` ``(B,)`` of the closest robot-world pair (no autograd)."""
    S = X.shape[1]
    Xd = X.detach()
    vals, rows, base = [], [], 0
    if buf["_ob_sphere_r"].shape[0]:
        v, r = sphere_min(Xd, buf["_ob_sphere_c"], buf["_ob_sphere_rsum"])
        vals.append(v)
        rows.append(r)
        base += buf["_ob_sphere_r"].shape[0] * S
    if buf["_ob_box_h"].shape[0]:
        v, r = box_min(Xd, buf["_ob_box_c"], buf["_ob_box_R"], buf["_ob_box_h"], buf["radii"])
        vals.append(v)
        rows.append(r + base)
        base += buf["_ob_box_h"].shape[0] * S
    if buf["_ob_capsule_r"].shape[0]:
        v, r = capsule_min(Xd, buf["_ob_capsule_a"], buf["_ob_capsule_d"], buf["_ob_capsule_rsum"])
        vals.append(v)
        rows.append(r + base)
    if len(vals) == 1:
        return vals[0], rows[0]
    value, k = torch.stack(vals).min(0, keepdim=True)
    return value[0], torch.stack(rows).gather(0, k)[0]

def world_pair(buf: dict[str, Tensor], X: Tensor, row: Tensor) -> Tensor:
    """Exact signed distance ``(B,)`` of the pair ``row`` of each configuration (autograd flows through ``X``)."""
    S = X.shape[1]
    element, sphere = torch.div(row, S, rounding_mode="floor"), row % S
    x = X.permute(2, 1, 0)[torch.arange(X.shape[2], device=X.device), sphere]  # (B, 3)
    ns, nb, nc = buf["_ob_sphere_r"].shape[0], buf["_ob_box_h"].shape[0], buf["_ob_capsule_r"].shape[0]
    out = None
    if nc:
        k = (element - ns - nb).clamp(0, nc - 1)
        out = capsule_pair(x, buf["_ob_capsule_a"][k], buf["_ob_capsule_d"][k], buf["_ob_capsule_rsum"][k, sphere])
    if nb:
        k = (element - ns).clamp(0, nb - 1)
        d = box_pair(x, buf["_ob_box_c"][k], buf["_ob_box_R"][k], buf["_ob_box_h"][k], buf["radii"][sphere])
        out = d if out is None else torch.where(element < ns + nb, d, out)
    if ns:
        k = element.clamp_max(ns - 1)
        d = sphere_pair(x, buf["_ob_sphere_c"][k], buf["_ob_sphere_rsum"][k, sphere])
        out = d if out is None else torch.where(element < ns, d, out)
    assert out is not None
    return out

def self_pair(X: Tensor, i: Tensor, j: Tensor, rsum: Tensor, pair: Tensor) -> Tensor:
    """Exact signed distance ``(B,)`` of self pair ``pair`` of each configuration."""
    b = torch.arange(X.shape[2], device=X.device)
    Xb = X.permute(2, 1, 0)
    return sphere_pair(Xb[b, i[pair]], Xb[b, j[pair]], rsum[pair])
