"""The ``state_dict`` round trip of a fitted :class:`~torch_manifold.gp.ManifoldGP`.

A fitted model's sample buffers have data-dependent sizes, so loading resizes them before torch copies into them;
the method, chunk budget and backend travel as extra state; :meth:`StateDictMixin.from_state_dict` rebuilds a model
from a state dict alone; moving the module (``.to()``) drops the cached query plans.
"""
from __future__ import annotations

from typing import Any

import torch

#: the buffers whose sizes depend on the fit.
SAMPLE_BUFFERS = ("X", "center", "x_sq", "alpha", "L", "alpha2", "source")


class StateDictMixin:
    """``nn.Module`` hooks of the model's state (mixed in before ``nn.Module``)."""

    _cache: dict
    _backend: str
    method: str
    chunk_elements: int
    backend: str

    def get_extra_state(self) -> dict:
        return {"method": self.method, "chunk_elements": self.chunk_elements, "backend": self._backend}

    def set_extra_state(self, state: dict) -> None:
        self.method = state.get("method", "exact")
        self.chunk_elements = int(state.get("chunk_elements", self.chunk_elements))
        self.backend = state.get("backend", "auto")

    def _load_from_state_dict(self, state_dict: dict, prefix: str, *args: Any, **kwargs: Any) -> None:
        # the sample buffers have data-dependent sizes: resize them before torch copies into them
        for name in SAMPLE_BUFFERS:
            key = prefix + name
            if key in state_dict and state_dict[key].shape != getattr(self, name).shape:
                setattr(self, name, torch.empty_like(state_dict[key], dtype=getattr(self, name).dtype))
        self._cache.clear()
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)  # type: ignore[misc]

    @classmethod
    def from_state_dict(cls, state_dict: dict) -> Any:
        """Rebuild a fitted module from ``gp.state_dict()`` (no samples needed)."""
        ratio = float(state_dict.get("scale_ratio", 0.0))
        model: Any = cls  # the model class this is mixed into
        gp = model(
            int(state_dict["kernel.periodic"].numel()),
            float(state_dict["kernel.lengthscale"]),
            float(state_dict["noise"]),
            state_dict["kernel.periodic"],
            scale_ratio=ratio if ratio > 0 else None,
            periodic_mode="wrap" if bool(state_dict.get("kernel.wrap", False)) else "chordal",
        )
        gp.load_state_dict(state_dict)
        return gp

    def _apply(self, fn: Any, *args: Any, **kwargs: Any) -> Any:
        self._cache = {}
        return super()._apply(fn, *args, **kwargs)  # type: ignore[misc]
