"""Deprecated argument and attribute names of the query layer, kept working for one release."""
from __future__ import annotations

import warnings
from typing import Any

from ..errors import ManifoldError


def renamed_argument(old_value: Any, new_value: Any, new_default: Any, old: str, new: str, where: str) -> Any:
    """The value of a keyword renamed from ``old`` to ``new`` in ``where``.

    ``old_value`` is ``None`` when the caller did not use the old name; otherwise a ``DeprecationWarning``
    is emitted and the old value is used. Passing both names (``new_value != new_default``) is an error.
    """
    if old_value is None:
        return new_value
    warnings.warn(
        f"{where}({old}=...) is deprecated, use {new}=... (the old name goes in the next release)",
        DeprecationWarning,
        stacklevel=3,
    )
    if new_value != new_default:
        raise ManifoldError(f"{where}: pass {new}= only (got both {old}= and {new}=)")
    return old_value


def renamed_attribute(owner: str, old: str, new: str) -> None:
    """Warn that ``owner.old`` is deprecated in favour of ``owner.new``."""
    warnings.warn(
        f"{owner}.{old} is deprecated, use {owner}.{new} (the old name goes in the next release)",
        DeprecationWarning,
        stacklevel=3,
    )
