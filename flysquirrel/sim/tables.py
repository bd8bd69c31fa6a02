"""Linear interpolation in tables sampled uniformly on [0, 1] (the membrane tables over the opening).

The cell of an opening is found once (`grid_cell`) and read from every table on that grid (`lerp_cell`).
"""

from __future__ import annotations

from torch import Tensor


def interp_uniform(table: Tensor, x: Tensor) -> Tensor:
    """Linear interpolation of table (M,) or (M, k) sampled uniformly on [0, 1], at x (N,) -> (N,), (N, k).

    An (M, k) table gives a component-major (N, k) result (rotation.py, layout).
    """
    return lerp_cell(table, *grid_cell(x, table.shape[0]))


def grid_cell(x: Tensor, size: int) -> tuple[Tensor, Tensor]:
    """Cell i0 in [0, size - 2] of x (N,) on a uniform grid of `size` points over [0, 1], and frac in it."""
    m = size - 1
    pos = x.clamp(0.0, 1.0) * m
    i0 = pos.floor().long().clamp(max=m - 1)
    return i0, pos - i0.to(pos.dtype)


def lerp_cell(table: Tensor, i0: Tensor, frac: Tensor) -> Tensor:
    """table[i0] + (table[i0 + 1] - table[i0]) frac for a table (M,) or (M, k), -> (N,) or (N, k).

    Gathers along the contiguous grid axis: the (M, k) table is read as k rows (k, M), which gives
    the component-major result directly.
    """
    rows = table.mT.contiguous() if table.dim() > 1 else table  # (k, M) or (M,)
    lo, hi = rows.index_select(-1, i0), rows.index_select(-1, i0 + 1)
    value = lo + (hi - lo) * frac
    return value.mT if table.dim() > 1 else value
