"""What a build computes, as one picklable object (:class:`AtlasSpec`), and the arguments a resume compares.

The spec travels to every worker (a process or a Ray task); a chunk is computed from the spec and its index alone,
so its content does not depend on which worker runs it, how many there are, or in what order chunks finish.
:meth:`AtlasSpec.arguments` is the JSON-able record stored in the atlas (attribute ``arguments``);
:func:`differing` names the entries in which two records differ (a resume with other arguments is refused with
them).
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..errors import ManifoldError, ManifoldTypeError
from ..tasks.base import TaskMap
from .poses import task_fingerprint

FORMAT_VERSION = 1
"""Layout version of the store (attribute ``format_version``); a store of another version is refused."""

SEARCH = "chunk-batched-1"
"""How a pose's values are computed (``arguments["search"]``): a store computed another way (a store of the
per-pose search before it has no such entry) stays readable, but a resume or an append with this library is refused
naming ``search``, so no store mixes the two."""

DEFAULT_SETTINGS: dict[str, Any] = dict(step=0.5, tol=1e-6, proof_tol=1e-6, n_guesses=32, max_components=4,
                                        n_component_guesses=32, max_steps=400, n_spread=16, ascent=False)
"""Per-pose settings (``build_atlas(settings=...)`` overrides them):

* ``step``: the traversal step (rad) of :func:`~torch_manifold.sample_manifold`; ``tol`` its residual tolerance;
* ``proof_tol``: largest task residual (checked by ``task.residual`` at the stored configuration) a reachable pose
  may have;
* ``n_guesses``, ``max_components``, ``n_component_guesses``, ``max_steps``: the sampler's search and budget;
* ``n_spread``: spread samples stored per pose (farthest-point order);
* ``ascent``: refine each criterion's best sample by :func:`~torch_manifold.redundancy.optimize_on_manifold`
  (projected gradient ascent, about 5-10x the pose's sampling time) instead of keeping the best sample.
"""


@dataclass
class AtlasSpec:
    """Everything a chunk needs.

    Attributes:
        task: the task map.
        criteria: ``name -> criterion`` (``q (B, n) -> (B,)``, larger is better).
        positions: ``(P, D)`` float64; ``orientations``: ``(O, 3, 3)`` float64.
        chunk: positions per chunk (a chunk holds ``chunk * O`` poses).
        seed: the build's seed; pose ``(p, o)`` is sampled with :func:`pose_seed` ``(seed, p, o)``.
        settings: :data:`DEFAULT_SETTINGS` with the caller's overrides.
        grid: the :class:`~.grid.Grid` as a dict (``lower``, ``upper``, ``resolution``) or None.
    """

    task: TaskMap
    criteria: dict[str, Callable]
    positions: np.ndarray
    orientations: np.ndarray
    chunk: int
    seed: int
    settings: dict[str, Any] = field(default_factory=dict)
    grid: dict | None = None

    @property
    def n_chunks(self) -> int:
        """Number of chunks, ``ceil(P / chunk)``."""
        return int(math.ceil(self.positions.shape[0] / self.chunk))

    def chunk_range(self, index: int) -> tuple[int, int]:
        """``(start, stop)`` positions of chunk ``index``."""
        start = int(index) * self.chunk
        return start, min(start + self.chunk, self.positions.shape[0])

    def arguments(self) -> dict:
        """The JSON-able record a resume compares (everything that changes the content)."""
        return {
            "format_version": FORMAT_VERSION,
            "search": SEARCH,
            "library_version": _library_version(),
            "task": task_fingerprint(self.task),
            "criteria": {name: _describe(c) for name, c in self.criteria.items()},
            "positions_sha256": _sha(self.positions),
            "n_positions": int(self.positions.shape[0]),
            "orientations_sha256": _sha(self.orientations),
            "n_orientations": int(self.orientations.shape[0]),
            "grid": self.grid,
            "chunk": int(self.chunk),
            "seed": int(self.seed),
            "settings": {k: _plain(v) for k, v in sorted(self.settings.items())},
        }


def make_settings(overrides: dict | None) -> dict[str, Any]:
    """:data:`DEFAULT_SETTINGS` with ``overrides`` (unknown names refused)."""
    settings = dict(DEFAULT_SETTINGS)
    unknown = set(overrides or {}) - set(settings)
    if unknown:
        raise ManifoldError(f"settings: unknown names {sorted(unknown)}; known: {sorted(settings)}")
    settings.update(overrides or {})
    for name in ("step", "tol", "proof_tol"):
        if not (isinstance(settings[name], (int, float)) and math.isfinite(settings[name]) and settings[name] > 0):
            raise ManifoldError(f"settings[{name!r}] must be a finite number > 0, got {settings[name]!r}")
    for name in ("n_guesses", "max_components", "n_component_guesses", "max_steps", "n_spread"):
        if not isinstance(settings[name], int) or settings[name] < 1:
            raise ManifoldError(f"settings[{name!r}] must be an int >= 1, got {settings[name]!r}")
    return settings


def named_criteria(criteria) -> dict[str, Callable]:
    """``name -> criterion`` from a dict or a sequence (names: the class name in snake case, made unique)."""
    if isinstance(criteria, dict):
        items = list(criteria.items())
    else:
        items = [(_snake(type(c).__name__ if not hasattr(c, "__name__") else c.__name__), c) for c in criteria]
    out: dict[str, Callable] = {}
    for name, c in items:
        if not callable(c):
            raise ManifoldTypeError(f"criteria: {name!r} is not callable q (B, n) -> (B,)")
        if not isinstance(name, str) or not name.isidentifier():
            raise ManifoldError(f"criteria: names must be identifiers, got {name!r}")
        base, k = name, 2
        while name in out:
            name, k = f"{base}_{k}", k + 1
        out[name] = c
    return out


def pose_seed(seed: int, p: int, o: int) -> int:
    """The seed of pose ``(p, o)``: independent of the chunk, the worker and the order."""
    return int(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(p), int(o)]).generate_state(1)[0] >> 1)


def differing(stored: dict, given: dict, prefix: str = "") -> list[str]:
    """The keys (dotted paths) whose values differ between two :meth:`AtlasSpec.arguments` records."""
    names = []
    for key in sorted(set(stored) | set(given)):
        a, b = stored.get(key), given.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            names += differing(a, b, f"{prefix}{key}.")
        elif a != b:
            names.append(f"{prefix}{key}")
    return names


def _describe(c) -> str:
    return " ".join((repr(c) if hasattr(c, "forward") else getattr(c, "__qualname__", type(c).__name__)).split())


def _sha(arr: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(arr, dtype=np.float64).tobytes()).hexdigest()


def _plain(v):
    return v.item() if hasattr(v, "item") else v


def _snake(name: str) -> str:
    return "".join(f"_{ch.lower()}" if ch.isupper() and i else ch.lower() for i, ch in enumerate(name))


def _library_version() -> str:
    try:
        from importlib.metadata import version
        return version("torch-manifold")
    except Exception:  # pragma: no cover - not installed
        return "unknown"


__all__ = ["AtlasSpec", "DEFAULT_SETTINGS", "FORMAT_VERSION", "make_settings", "named_criteria", "pose_seed",
           "differing"]
