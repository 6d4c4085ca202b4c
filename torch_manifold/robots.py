"""Robots shipped with the package, loaded by name: ``torch_manifold.robots.load("panda")``."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

from .errors import ManifoldError

_FILES = {
    "panda": "panda.urdf",
    "planar3": "planar3.urdf",
}


def available() -> list[str]:
    """Names accepted by :func:`urdf_path` and :func:`load`."""
    return sorted(_FILES)


def urdf_path(name: str) -> Path:
    """Filesystem path of a shipped robot's URDF (works after a non-editable install)."""
    if name not in _FILES:
        raise ManifoldError(f"unknown robot {name!r}; available: {available()}")
    path = Path(str(resources.files("torch_manifold.robot_files").joinpath(_FILES[name])))
    if not path.is_file():
        raise FileNotFoundError(f"robot file {path} is missing from the installation")
    return path


PLANAR3_LINK_LENGTHS = (0.3, 0.25, 0.2)
"""Link lengths (m) of the shipped 3-link planar arm ``planar3`` (``robots/planar3.urdf``)."""

PANDA_DEFAULT_END_LINK = "panda_link8"
"""The Panda's flange; other useful end links: ``panda_hand``, ``panda_hand_tcp``, fingers."""


def load(name: str, kind: str | None = None, end_link: str | None = None, **kwargs):
    """Task map of a shipped robot.

    * ``"panda"``: :class:`~torch_manifold.ChainTask` from ``panda_link0`` to ``end_link``
      (default ``panda_link8``, the flange), ``kind`` default ``"pose"``; ``kwargs`` go to
      :meth:`ChainTask.from_urdf` (``components``, ``tool_axis``, ``base_link``, ``dtype``, ``backend``).
    * ``"planar3"``: :class:`~torch_manifold.PlanarArm` with link lengths
      :data:`PLANAR3_LINK_LENGTHS`; ``kwargs`` go to its constructor (e.g. ``components=("x",)``,
      ``backend``).
      It has no ``kind``/``end_link``: the task is the tip position.
    """
    from .tasks import ChainTask, PlanarArm

    path = urdf_path(name)
    if name == "planar3":
        if kind is not None or end_link is not None:
            raise ManifoldError("planar3 loads as a PlanarArm (tip position task): kind= and end_link= do not apply")
        return PlanarArm(PLANAR3_LINK_LENGTHS, **kwargs)
    return ChainTask.from_urdf(path, end_link=end_link or PANDA_DEFAULT_END_LINK, kind=kind or "pose", **kwargs)


def compiled_chain(name: str, end_link: str | None = None, base_link: str | None = None, **kwargs):
    """:class:`~torch_manifold.kinematics.CompiledChain` of a shipped robot (``planar3`` ends at ``tip``)."""
    from .kinematics import CompiledChain

    default = PANDA_DEFAULT_END_LINK if name == "panda" else "tip"
    return CompiledChain.from_urdf(urdf_path(name), end_link or default, base_link, **kwargs)
