"""The disk cache of the collision layer: automatic allowed-collision matrices (:mod:`.acm`) and sphere covers.

One root (:func:`cache_root`): ``$TORCH_MANIFOLD_CACHE``, else ``$XDG_CACHE_HOME/torch_manifold``, else
``~/.cache/torch_manifold``; the matrices go to its ``acm/`` folder, the fitted covers of mesh elements to
``spheres/``. Files are written atomically (a temporary file in the same folder, then renamed), so a reader sees
a whole file or none; a folder that cannot be written is logged and skipped (the result is still returned).

Sphere covers (:func:`load_cover` / :func:`store_cover`): fitting a mesh's cover (:func:`~.spheres.fit_convex`)
takes seconds per mesh, so a robot's first build took tens of seconds in every new process. A cover is keyed
(:func:`cover_key`) by the mesh file's content (SHA-256 of its bytes), the hull vertices fitted, the scale, the
tolerance (``max_overshoot``), ``max_spheres``, :data:`COVER_VERSION` and the fitting code (:mod:`.spheres`'
source): a changed file, scale, setting or fitting code misses. A file that cannot be read, or that holds
another key (a foreign or truncated file), is ignored with a :class:`~torch_manifold.errors.ManifoldWarning` and
the cover is fitted again (and written over it).
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import json
import logging
import os
import warnings
from pathlib import Path

import numpy as np

from ..errors import ManifoldWarning
from .spheres import SphereFit

logger = logging.getLogger(__name__)

CACHE_ENV = "TORCH_MANIFOLD_CACHE"
"""Environment variable naming the cache folder (matrices in its ``acm/``, sphere covers in its ``spheres/``)."""
COVER_VERSION = 1
"""Format of a cached cover; bump when the file layout or what a cover means changes."""


def cache_root() -> Path:
    """``$TORCH_MANIFOLD_CACHE``, else ``$XDG_CACHE_HOME/torch_manifold``, else ``~/.cache/torch_manifold``."""
    root = os.environ.get(CACHE_ENV)
    if root:
        return Path(root).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "torch_manifold"


def atomic_write(path: Path, data: bytes, what: str) -> bool:
    """Write ``data`` to ``path`` through a temporary file in its folder; False (logged) where it cannot."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(data)
        tmp.replace(path)
        return True
    except OSError as err:
        logger.warning("cannot write the %s cache %s (%s; set %s to a writable folder)", what, path, err, CACHE_ENV)
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        return False


# ------------------------------------------------------------------------------------------- sphere covers
_FILE_HASHES: dict[tuple[str, int, int], str] = {}
_CODE_HASH: list[str] = []


def file_hash(path: Path) -> str:
    """SHA-256 of a file's bytes (remembered per path, size and modification time in this process)."""
    stat = path.stat()
    memo = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    if memo not in _FILE_HASHES:
        _FILE_HASHES[memo] = hashlib.sha256(path.read_bytes()).hexdigest()
    return _FILE_HASHES[memo]


def _code_hash() -> str:
    if not _CODE_HASH:
        _CODE_HASH.append(hashlib.sha256(Path(__file__).with_name("spheres.py").read_bytes()).hexdigest())
    return _CODE_HASH[0]


def cover_key(path: Path, scale: np.ndarray, vertices: np.ndarray, tol: float, max_spheres: int) -> str:
    """SHA-256 over what decides a mesh element's cover (module docstring)."""
    parts = {
        "version": COVER_VERSION, "code": _code_hash(), "file": file_hash(path),
        "vertices": hashlib.sha256(np.ascontiguousarray(vertices, dtype=np.float64).tobytes()).hexdigest(),
        "scale": [float(v).hex() for v in np.asarray(scale, dtype=np.float64).ravel()],
        "tol": float(tol).hex(), "max_spheres": int(max_spheres),
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


def cover_path(key: str) -> Path:
    return cache_root() / "spheres" / f"{key[:32]}.npz"


def load_cover(key: str) -> SphereFit | None:
    """The cover cached under ``key``, or None (missing; unreadable or foreign: warned)."""
    path = cover_path(key)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            version, stored = int(data["version"]), str(data["key"])
            centres, radii, overshoot = data["centres"], data["radii"], float(data["overshoot"])
        if version != COVER_VERSION or stored != key:
            raise ValueError(f"it holds {'version ' + str(version) if version != COVER_VERSION else 'another key'}")
        if centres.dtype != np.float64 or radii.dtype != np.float64 or centres.shape != (len(radii), 3) \
                or not (np.isfinite(centres).all() and np.isfinite(radii).all() and np.isfinite(overshoot)):
            raise ValueError("malformed arrays")
    except Exception as err:  # a truncated zip, a foreign file, missing arrays: fit again, never crash
        warnings.warn(f"sphere cover cache file {path} is unreadable or foreign ({type(err).__name__}: {err}): "
                      "fitting the cover again", ManifoldWarning, stacklevel=2)
        return None
    return SphereFit(centres, radii, overshoot)


def store_cover(key: str, fit: SphereFit) -> bool:
    """Write ``fit`` under ``key`` (atomically); False where the folder cannot be written (logged)."""
    buffer = io.BytesIO()
    np.savez(buffer, version=np.int64(COVER_VERSION), key=np.str_(key), overshoot=np.float64(fit.overshoot),
             centres=np.ascontiguousarray(fit.centres, dtype=np.float64),
             radii=np.ascontiguousarray(fit.radii, dtype=np.float64))
    return atomic_write(cover_path(key), buffer.getvalue(), "sphere cover")


__all__ = ["CACHE_ENV", "COVER_VERSION", "atomic_write", "cache_root", "cover_key", "cover_path", "file_hash",
           "load_cover", "store_cover"]
