"""Node-major tridiagonal solves, for the Newton systems of
:class:`~scmarl.physics.solver.RichardsSolver` (:func:`tridiagonal_solve` picks a dense LAPACK
solve or the Thomas algorithm, :func:`thomas_solve`)."""

from __future__ import annotations

import torch
from torch import Tensor

#: Batches up to this many columns (and grids up to DENSE_SOLVE_MAX_NODES) solve the Newton
#: systems densely; larger ones use the Thomas algorithm.
DENSE_SOLVE_MAX_COLUMNS = 1
DENSE_SOLVE_MAX_NODES = 64


def tridiagonal_solve(lower: Tensor, diag: Tensor, upper: Tensor, rhs: Tensor) -> Tensor:
    """Solve the node-major tridiagonal systems of :func:`thomas_solve`, choosing the method.

    A single column uses one dense LAPACK solve (a handful of kernel launches instead of the
    Thomas recursion's ~6 per node: about 7× faster here); batches use the Thomas algorithm
    (batched dense solves were slower than Thomas at every batch size measured on CPU).
    """
    if diag.shape[1] > DENSE_SOLVE_MAX_COLUMNS or diag.shape[0] > DENSE_SOLVE_MAX_NODES:
        return thomas_solve(lower, diag, upper, rhs)
    a = (
        torch.diag_embed(diag.T)
        + torch.diag_embed(upper[:-1].T, offset=1)
        + torch.diag_embed(lower[1:].T, offset=-1)
    )
    return torch.linalg.solve(a, rhs.T.unsqueeze(-1)).squeeze(-1).T


def thomas_solve(lower: Tensor, diag: Tensor, upper: Tensor, rhs: Tensor) -> Tensor:
    """Solve tridiagonal systems along dim 0 (node-major): ``lower[i]·x[i−1] + diag[i]·x[i] +
    upper[i]·x[i+1] = rhs[i]``; ``lower[0]`` and ``upper[-1]`` are ignored.

    Examples:
        >>> d = torch.full((3, 1), 2.0); o = -torch.ones(3, 1)
        >>> x = thomas_solve(o, d, o, torch.tensor([[1.0], [0.0], [1.0]]))
        >>> bool(torch.allclose(x, torch.ones(3, 1)))
        True
    """
    n = diag.shape[0]
    cp = [None] * n
    dp = [None] * n
    cp[0] = upper[0] / diag[0]
    dp[0] = rhs[0] / diag[0]
    for i in range(1, n):
        denom = diag[i] - lower[i] * cp[i - 1]
        cp[i] = upper[i] / denom
        dp[i] = (rhs[i] - lower[i] * dp[i - 1]) / denom
    x = [None] * n
    x[-1] = dp[-1]
    for i in range(n - 2, -1, -1):
        x[i] = dp[i] - cp[i] * x[i + 1]
    return torch.stack(x)
