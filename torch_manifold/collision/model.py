"""CollisionModel: the robot as spheres, the world as shapes, signed clearance as one batched torch op.

``forward(q) -> (B,)`` is the smallest signed distance in metres (negative = penetration) over every
robot-sphere / world-object pair and every checkable self-collision sphere pair. Conservative: the
spheres contain the URDF's collision geometry (see :mod:`.spheres`), so ``forward(q) > 0`` implies the
true geometry is free; the value is at most ``overshoot`` (per link, ``model.overshoot``) below the
true robot-world distance and ``2 * max overshoot`` below a true link-link distance.

Clearances are evaluated per chunk of configurations (:mod:`.chunks`: the torch kernels, their numpy twins for
small plain float64 chunks, the compiled loop with numba); the robot spheres are laid out for it by
:mod:`.sphere_layout`.
"""
from __future__ import annotations

import copy
import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
import torch.autograd.forward_ad as _forward_ad
from torch import nn

from ..arrays import plain_float64
from ..kinematics.numpy_chain import CheckedNumpyChain
from ..validation import as_batch
from .acm import AcmSettings, AllowedCollisionMatrix, automatic_matrix
from .chunks import array_views, chunk_on_arrays, chunk_on_tensors, smooth_value_and_gradient, softmin
from .compiled_clearance import smooth_clearance
from .distances import CollisionDistances, closest_pairs, explain_lines
from .errors import CollisionError, refuse_half
from .health import check_model
from .motion import segment_bound
from .narrow import NarrowPhase
from .robot import RobotSpheres, build_robot_spheres, checkable_pairs
from .self_pairs import disabled_links, srdf_source, wants_matrix
from .shapes import Obstacle, check_obstacles, finite, pack_obstacles, positive
from .sphere_layout import sphere_buffers
from .urdf_geometry import PackageDirs

Tensor = torch.Tensor
logger = logging.getLogger(__name__)

CHUNK_ELEMENTS = 1 << 22
"""Most (configuration, pair) distances one chunk evaluates (world elements x spheres + self pairs, per row): the
configurations of a chunk are ``min(chunk, CHUNK_ELEMENTS // pairs)`` (at least one), so a large point cloud
bounds a query's memory by this, not by the batch (about 32 MB a float64 buffer)."""

NUMPY_MAX_ROWS = 512
"""Largest chunk of plain CPU float64 rows whose hard min runs on arrays (:mod:`._kernels_numpy`); above it
torch's batched kernels cost as much or less (``benchmarks/bench_collision.py``)."""


class CollisionModel(nn.Module):
    """Signed clearance of a robot chain against a world of obstacles and against itself.

    Build it with :meth:`from_task` or :meth:`from_urdf`. Args (keywords of both):
        obstacles: a list of :class:`Sphere`, :class:`Box`, :class:`Capsule`, :class:`PointCloud`
            (replace later with :meth:`set_obstacles`).
        self_collision: check link pairs (default True; see :mod:`.robot` for the excluded pairs).
        srdf: where the self pairs that are never checked come from:
            ``"auto"`` (default): the SRDF the URDF file's package ships (:func:`~.srdf.find_srdf`: beside the
            URDF, in ``srdf/`` or ``config/`` beside its folder, whatever its name; the shipped Panda has
            ``robots/panda.srdf``), else (none found, or the URDF given as text) the automatic allowed-collision
            matrix (:mod:`.acm`: adjacent links, pairs in collision in the default state and on nearly all
            random configurations by exact geometry; computed once per robot and cached on disk);
            an SRDF path or XML text: its ``<disable_collisions>`` pairs (either order);
            ``"acm"``: the automatic matrix even where an SRDF exists;
            ``None``: nothing disabled, every pair but adjacent links is checked.
        acm: :class:`~.acm.AcmSettings` of the automatic matrix (samples, thresholds, ``never``, cache).
        allowed_collisions: more ``(link_a, link_b)`` pairs never checked.
        max_overshoot: how far (m) the spheres may reach past the true geometry (default 0.03).
        joint_values: values of joints outside the chain (the fingers), see :mod:`.robot`.
        links: only these links (default: all with geometry below the base).
        package_dirs: where ``package://`` meshes live (``{"pkg": path}`` or a list of folders).
        smooth: default temperature (m) of the smooth min, ``None`` for the hard min.
        chunk: configurations per chunk of the batch (bounds memory; fewer where the pairs of one configuration
            are many, see :data:`CHUNK_ELEMENTS`).
        narrow_phase: decide the configurations the spheres call colliding within their overshoot band by exact
            distances (:mod:`.narrow`; coal through pinocchio): ``None`` (default) where pinocchio and coal are
            installed, ``True`` always (raises without them), ``False`` the spheres alone.

    Attributes: ``chain`` (a private copy of the compiled chain), ``link_names``, ``skipped_links``,
    ``overshoot`` (per link), ``max_overshoot`` (the bound met), ``self_pairs`` (link-name pairs checked),
    ``excluded_pairs`` (``{pair: reason}``; ``"acm Always"`` etc. for the automatic matrix's), ``srdf`` (the
    SRDF read, None for none), ``srdf_choice`` (:class:`~.srdf.SrdfChoice` of ``"auto"``: which file and why,
    also logged), ``acm`` (the :class:`~.acm.AllowedCollisionMatrix` used, None for none; ``acm.report()``),
    ``held_joints``, ``obstacles``, ``narrow_phase`` (the
    :class:`~torch_manifold.collision.narrow.NarrowPhase` of the hard decision, ``None`` for the spheres alone;
    :attr:`hard_test` says which), buffers ``radii (S,)``, ``sphere_link (S,)``.
    """

    radii: Tensor
    sphere_link: Tensor
    _W: Tensor
    _frames_used: Tensor
    _link_anchor: Tensor
    _link_offset: Tensor
    _self_i: Tensor
    _self_j: Tensor
    _self_rsum: Tensor
    _ob_owner: Tensor
    _levers: Tensor
    _sphere_anchor: Tensor
    _sphere_local: Tensor
    _rates: Tensor

    def __init__(self, chain, urdf: str | os.PathLike, obstacles: Sequence[Obstacle] | None = None,
                 self_collision: bool = True, srdf: str | os.PathLike | None = "auto",
                 allowed_collisions: Sequence[tuple[str, str]] = (), max_overshoot: float = 0.03,
                 joint_values: Mapping[str, float] | None = None, links: Sequence[str] | None = None,
                 package_dirs: PackageDirs = None, smooth: float | None = None, chunk: int = 1024,
                 max_spheres: int = 64, narrow_phase: bool | None = None, acm: AcmSettings | None = None) -> None:
        super().__init__()
        from ..kinematics.urdf_source import read_urdf_text

        if not hasattr(chain, "joint_frames"):
            raise CollisionError(f"chain must be a CompiledChain, got {type(chain).__name__}")
        refuse_half(chain.dtype, "the chain")
        tol = positive(max_overshoot, "max_overshoot")
        self.chunk = int(positive(chunk, "chunk"))
        self.smooth = None if smooth is None else positive(smooth, "smooth")
        text = read_urdf_text(urdf)
        urdf_dir = None if text is urdf else Path(urdf).resolve().parent
        self.chain = copy.deepcopy(chain)
        self._frames_twin: CheckedNumpyChain | None = CheckedNumpyChain(self.chain)
        self.urdf_source = urdf  # path or XML text, and where its meshes live (for references and pictures)
        self.package_dirs = package_dirs
        geo = build_robot_spheres(text, urdf_dir, self.chain, tol, joint_values, links, package_dirs, max_spheres)
        self.geometry: RobotSpheres = geo
        self.link_names = list(geo.link_names)
        self.skipped_links = list(geo.skipped)
        self.overshoot = dict(geo.overshoot)
        self.max_overshoot = max(self.overshoot.values())
        self.held_joints = dict(geo.held)
        self.notes = list(geo.notes)
        self.srdf, self.srdf_choice = srdf_source(srdf, None if urdf_dir is None else Path(urdf), self.link_names)
        if self.srdf_choice is not None:
            logger.info("collision model of %s: %s", Path(urdf).name, self.srdf_choice.reason)
        disabled = disabled_links(self.srdf, allowed_collisions, self.link_names)
        self._set_self_pairs(geo, disabled if self_collision else None)
        self.acm: AllowedCollisionMatrix | None = None
        if self.self_pairs and wants_matrix(srdf, self.srdf):
            self.acm = automatic_matrix(self, acm)
            self._set_self_pairs(geo, disabled + [(a, b, f"acm {why}") for a, b, why in self.acm.disabled()])
        self.obstacles: list[Obstacle] = []
        self.set_obstacles(obstacles)
        self.narrow_phase: NarrowPhase | None = NarrowPhase.configured(narrow_phase)
        check_model(self, tol, max_spheres)  # warns: covers past their bound, every configuration in collision

    def _apply(self, fn, *args, **kwargs):
        out = super()._apply(fn, *args, **kwargs)
        twin = getattr(self, "_frames_twin", None)
        if twin is not None:  # the chain may have moved or been rounded: check again on first use
            twin.reset()
        return out

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_task(cls, task, obstacles: Sequence[Obstacle] | None = None, urdf: str | os.PathLike | None = None,
                  **kwargs: Any) -> CollisionModel:
        """Model of a :class:`~torch_manifold.ChainTask`'s chain (its URDF file, or ``urdf=`` for text/pk chains)."""
        chain = getattr(task, "chain", task)
        urdf = urdf if urdf is not None else getattr(chain, "urdf_path", None)
        if urdf is None:
            raise CollisionError(
                "this task's chain was not compiled from a URDF file: pass urdf= (a path or the XML text)")
        return cls(chain, urdf, obstacles=obstacles, **kwargs)

    @classmethod
    def from_urdf(cls, path_or_string: str | os.PathLike, end_link: str, base_link: str | None = None,
                  obstacles: Sequence[Obstacle] | None = None, dtype: torch.dtype = torch.float64,
                  **kwargs: Any) -> CollisionModel:
        """Model of the chain ``base_link -> end_link`` of a URDF path or XML string."""
        from ..kinematics import CompiledChain
        from ..kinematics.urdf_source import read_urdf_text
        from .robot import kinematic_text

        text = read_urdf_text(path_or_string)  # geometry stripped: the kinematics never need it
        chain = CompiledChain.from_urdf(kinematic_text(text), end_link, base_link, dtype=dtype)
        if text is not path_or_string:
            chain.urdf_path = Path(path_or_string)
        return cls(chain, path_or_string, obstacles=obstacles, **kwargs)

    def _set_self_pairs(self, geo: RobotSpheres, disabled: list[tuple[str, ...]] | None) -> None:
        """Check every pair :func:`checkable_pairs` allows but ``disabled`` (``None``: no self-collision at all)
        and register the spheres for them."""
        pairs, self.excluded_pairs = checkable_pairs(geo, disabled or [])
        pairs = pairs if disabled is not None else []
        self.self_pairs = [(self.link_names[i], self.link_names[j]) for i, j in pairs]
        self._register_spheres(geo, pairs)

    def _register_spheres(self, geo: RobotSpheres, pairs: list[tuple[int, int]]) -> None:
        buffers, self._bounded = sphere_buffers(self.chain, geo, pairs)
        for name, value in buffers.items():
            self.register_buffer(name, value)

    def set_obstacles(self, obstacles: Sequence[Obstacle] | Obstacle | None) -> CollisionModel:
        """Replace the world (a list of shapes, or ``None`` for none); the robot spheres are kept. Returns self."""
        obstacles = check_obstacles(obstacles)
        packed = pack_obstacles(obstacles, self.radii.dtype, self.radii.device)
        packed["sphere_rsum"] = packed["sphere_r"].unsqueeze(-1) + self.radii  # (Ns, S): r_o + rho_s
        packed["capsule_rsum"] = packed["capsule_r"].unsqueeze(-1) + self.radii
        for name, value in packed.items():
            self.register_buffer(f"_ob_{name}", value)
        self.obstacles = obstacles
        return self

    # ------------------------------------------------------------------ sizes
    @property
    def n(self) -> int:
        """Columns of ``q`` (the chain's variables)."""
        return self.chain.n

    @property
    def num_spheres(self) -> int:
        return int(self.radii.shape[0])

    @property
    def num_self_pairs(self) -> int:
        """Sphere pairs checked for self-collision."""
        return int(self._self_i.shape[0])

    @property
    def dtype(self) -> torch.dtype:
        """The model's dtype; refuses a model moved to half precision (millimetre radii and clearances round off
        there, and the kernels mix dtypes): use ``.float()`` or ``.double()``."""
        return refuse_half(self.radii.dtype, "the model")

    def _rows_per_chunk(self) -> int:
        """Configurations per chunk: :attr:`chunk`, fewer where one configuration has many pairs (CHUNK_ELEMENTS)."""
        pairs = int(self._ob_owner.shape[0]) * self.num_spheres + int(self._self_i.shape[0])
        return max(1, min(self.chunk, CHUNK_ELEMENTS // max(1, pairs)))

    # ------------------------------------------------------------------ hot path
    def _tensors(self) -> dict[str, Tensor]:
        """The buffers by name (a plain dict lookup: cheaper than module attribute access in the hot path)."""
        return self._buffers  # type: ignore[return-value]

    def _joint_frames(self, q: Tensor) -> Tensor:
        """``chain.joint_frames(q)`` ``(B, K, 4, 4)``; from the chain's numpy twin
        (:class:`~torch_manifold.kinematics.NumpyChain`, checked against it once) for a plain CPU float64 ``q``
        outside forward-mode AD, where numpy's stacked matmuls cost about half of torch's (and its compiled twin,
        with numba, a fraction of either)."""
        twin = self._frames_twin
        if twin is not None and plain_float64(q) and _forward_ad._current_level < 0 and twin.ready():
            return torch.from_numpy(twin.joint_frames(q.numpy()))
        return self.chain.joint_frames(q)

    def _centres(self, q: Tensor) -> Tensor:
        """Sphere centres ``(3, S, B)`` (component-major) at ``q: (B, n)`` in the model's dtype (unchecked)."""
        F = self._joint_frames(q).transpose(0, 1).reshape(-1, q.shape[0], 16)  # (frames, B, 16), no copy
        used = F.index_select(0, self._frames_used).permute(0, 2, 1).reshape(-1, q.shape[0])  # (16 K, B)
        return torch.mm(self._W, used).view(3, -1, q.shape[0])

    def link_poses(self, q: Tensor) -> Tensor:
        """Base-frame poses ``(B, L, 4, 4)`` of the model's links (``link_names``) at ``q: (B, n)`` or ``(n,)``."""
        q, single = as_batch(q, self.n)
        F = self.chain.joint_frames(q.to(device=self.radii.device, dtype=self.dtype))
        T = F.index_select(1, self._link_anchor) @ self._link_offset
        return T[0] if single else T

    def sphere_centres(self, q: Tensor) -> Tensor:
        """Base-frame centres ``(B, S, 3)`` of every sphere at ``q: (B, n)`` or ``(n,)`` (-> ``(S, 3)``)."""
        q, single = as_batch(q, self.n)
        X = self._centres(q.to(device=self.radii.device, dtype=self.dtype)).permute(2, 1, 0)
        return X[0] if single else X

    def _on_arrays(self, q: Tensor) -> bool:
        """Whether chunk ``q`` runs on arrays: a plain CPU float64 ``q`` (no gradient wanted) of at most
        :data:`NUMPY_MAX_ROWS` rows outside forward-mode AD, and the chain's numpy twin checked."""
        twin = self._frames_twin
        return (twin is not None and q.shape[0] <= NUMPY_MAX_ROWS and plain_float64(q)
                and _forward_ad._current_level < 0 and twin.ready())

    def _array_buffers(self) -> dict[str, np.ndarray]:
        """The buffers as numpy views by name (:func:`.chunks.array_views`)."""
        return array_views(self)

    def _chunk_on_arrays(self, q: np.ndarray, smooth: float | None, detail: bool) -> tuple[Tensor, ...]:
        """:meth:`_chunk` on arrays (:func:`.chunks.chunk_on_arrays`)."""
        assert self._frames_twin is not None
        return chunk_on_arrays(self._frames_twin, self._array_buffers(), q, smooth, detail)

    def _chunk(self, q: Tensor, smooth: float | None, detail: bool) -> tuple[Tensor, ...]:
        """``(world, self)`` minima ``(B,)`` of one chunk, plus the argmin indices when ``detail``: on arrays for
        small plain float64 chunks that want no gradient (:meth:`_on_arrays`), else by the torch kernels
        (:func:`.chunks.chunk_on_tensors`)."""
        if self._on_arrays(q):
            return self._chunk_on_arrays(q.numpy(), smooth, detail)
        return chunk_on_tensors(self._tensors(), self._centres(q), smooth, detail)

    def _batched(self, q: Tensor, smooth: float | None, detail: bool) -> tuple[tuple[Tensor, ...], bool]:
        q, single = as_batch(q, self.n)
        q = q.to(device=self.radii.device, dtype=self.dtype)
        if q.shape[0] == 0:  # an empty batch: empty clearances (and closest-pair indices)
            empty = q.new_zeros(0)
            idx = torch.zeros(0, dtype=torch.long, device=q.device)
            return ((empty, empty, idx, idx) if detail else (empty, empty)), single
        rows = self._rows_per_chunk()
        outs = [self._chunk(q[i:i + rows], smooth, detail) for i in range(0, q.shape[0], rows)]
        return tuple(torch.cat(parts) if len(outs) > 1 else parts[0] for parts in zip(*outs)), single

    # ------------------------------------------------------------------ public API
    def forward(self, q: Tensor, smooth: Any = ...) -> Tensor:
        """Signed clearance ``(B,)`` (``()`` for a single ``(n,)``) in metres: min over world and self pairs.

        ``smooth``: temperature of the smooth min (default: the model's ``smooth``; ``None`` = hard min).
        ``+inf`` when there is nothing to check (no obstacles and no self pairs).
        """
        t = self.smooth if smooth is ... else (None if smooth is None else positive(smooth, "smooth"))
        (world, self_d), single = self._batched(q, t, False)
        out = torch.minimum(world, self_d) if t is None else softmin(torch.stack((world, self_d)), t)
        return out[0] if single else out

    def smooth_distance_and_gradient(self, q: Tensor, smooth: float | None = None) -> tuple[Tensor, Tensor]:
        """The smooth clearance ``(B,)`` (``forward(q, smooth)``) and its gradient ``(B, n)`` at ``q: (B, n)``, no
        graph kept. ``smooth``: the temperature (default: the model's; one is needed). Plain CPU float64
        configurations take the compiled loop when numba is installed (:mod:`.compiled_clearance`), others one
        autograd pass; the gradient is zero where there is nothing to check (``+inf`` clearance)."""
        t = self.smooth if smooth is None else positive(smooth, "smooth")
        if t is None:
            raise CollisionError("smooth_distance_and_gradient needs a temperature: pass smooth= (m) or build the "
                                 "model with smooth=")
        q, _ = as_batch(q, self.n)
        q = q.to(device=self.radii.device, dtype=self.dtype)
        twin = self._frames_twin
        if (twin is not None and plain_float64(q) and _forward_ad._current_level < 0 and twin.ready()
                and twin.compiled is not None):
            _, _, c_np, grad_np = smooth_clearance(twin.compiled, self._array_buffers(), q.numpy(), t, True)
            return torch.from_numpy(c_np), torch.from_numpy(grad_np)
        return smooth_value_and_gradient(lambda x: self(x, smooth=t), q, self._rows_per_chunk())

    def distances(self, q: Tensor, smooth: float | None = None) -> CollisionDistances:
        """World and self clearances separately, with which pair is closest (see :class:`CollisionDistances`)."""
        t = None if smooth is None else positive(smooth, "smooth")
        (world, self_d, wi, si), _ = self._batched(q, t, True)
        return closest_pairs(self, world, self_d, wi, si)

    @torch.no_grad()
    def motion_bound(self, dq: Tensor) -> Tensor | None:
        """``(B,)``: the most the clearance can change along the straight joint-space segments ``q -> q + dq``
        (``dq: (B, n)``, metres; see :mod:`.motion`), or None when the chain has a prismatic joint.

        Every point of such a segment has clearance at least ``(d(q) + d(q + dq) - bound) / 2``.
        """
        if not self._bounded:
            return None
        travel = (dq.abs().to(self.dtype) @ self._rates) @ self._levers  # (B, S): the most each centre moves
        return segment_bound(travel, bool(self._ob_owner.shape[0]), self._self_i, self._self_j)

    @torch.no_grad()
    def is_free(self, q: Tensor, margin: float = 0.0) -> Tensor:
        """``(B,)`` bool (``()`` for a single ``(n,)``): free at ``margin``, by :meth:`decide_free` of the hard min
        (conservative: the spheres' answer, with the narrow phase deciding their overshoot band)."""
        q, single = as_batch(q, self.n)
        free = self.decide_free(q, self.forward(q, smooth=None), margin)
        return free[0] if single else free

    @torch.no_grad()
    def decide_free(self, q: Tensor, clearance: Tensor, margin: float = 0.0) -> Tensor:
        """``(B,)`` bool: ``q: (B, n)`` free at ``margin`` given its hard-min clearance ``(B,)`` (``forward(q)``):
        ``clearance > margin``, and where that is False within the spheres' overshoot band, the exact distances of
        the :attr:`narrow_phase` (:mod:`.narrow`) decide."""
        margin = finite(margin, "margin")
        if self.narrow_phase is None or q.shape[0] == 0:
            return clearance > margin
        return self.narrow_phase.decide(self, q, clearance, margin)

    @property
    def hard_test(self) -> str:
        """Which test :meth:`is_free` makes: ``"spheres"`` or ``"spheres + exact narrow phase"`` (``"spheres (the
        narrow phase failed: ...)"`` where its exact geometry could not be built)."""
        if self.narrow_phase is None:
            return "spheres"
        failed = self.narrow_phase.failed
        return "spheres + exact narrow phase" if failed is None else f"spheres (the narrow phase failed: {failed})"

    def free_fn(self, margin: float = 0.0) -> Callable[[Tensor], Tensor]:
        """A plain callable ``q (B, n) -> (B,) bool`` (:meth:`is_free` at ``margin``) for samplers and planners."""
        margin = finite(margin, "margin")
        return lambda q: self.is_free(q, margin)

    def explain(self, q: Tensor) -> list[str]:
        """One line per configuration naming the closest world pair and self pair (for diagnostics)."""
        return explain_lines(self, self.distances(q))

    def extra_repr(self) -> str:
        return (f"links={len(self.link_names)}, spheres={self.num_spheres}, self_pairs={self.num_self_pairs}, "
                f"obstacles={len(self.obstacles)}, max_overshoot={self.max_overshoot:.4f} m")


__all__ = ["CollisionModel", "CollisionDistances"]
