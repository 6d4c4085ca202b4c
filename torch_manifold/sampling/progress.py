"""Optional progress bars (tqdm) for sampling runs that take longer than a second."""
from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Callable


@contextlib.contextmanager
def progress_bar(enabled: bool, what: str, total: int) -> Iterator[Callable[[int], None]]:
    """Yield ``update(count)`` setting the bar to ``count`` of ``total``; a no-op when disabled or without tqdm.

    The bar appears only once the run has taken a second (tqdm's ``delay``).
    """
    bar = None
    if enabled:
        try:
            from tqdm.auto import tqdm
        except ImportError:  # progress is a nicety: tqdm is in the [viz] extra
            bar = None
        else:
            bar = tqdm(total=total, desc=f"sample_manifold: {what}", delay=1.0, leave=False)

    def update(count: int) -> None:
        if bar is not None:
            bar.n = min(int(count), total)
            bar.refresh()

    try:
        yield update
    finally:
        if bar is not None:
            bar.close()
