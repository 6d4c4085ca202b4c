"""Central finite differences, the independent reference of the Jacobian and gradient tests."""
import torch


def central_differences(fn, q: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """Derivative of ``fn`` at every row of ``q: (B, n)`` by central differences in each joint: ``(B, n)`` for a per-row
    scalar ``fn: (B, n) -> (B,)``, ``(B, m, n)`` for ``fn: (B, n) -> (B, m)``."""
    cols = []
    for j in range(q.shape[-1]):
        e = torch.zeros_like(q)
        e[:, j] = eps
        cols.append((fn(q + e) - fn(q - e)) / (2 * eps))
    return torch.stack(cols, -1)
