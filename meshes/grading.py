"""Graded 1D node sets across a chute: fine at the wall, exact nodes at chosen distances.

:func:`wall_graded_nodes` returns the distances from the wall of the vertical mesh lines
of a structured chute mesh (:func:`meshes.chute` with ``structured=True``):

* cells exactly ``wall_cell_size`` wide from the wall out to ``refinement_width``
  (rounded up to a whole number of wall cells);
* beyond it the cell width grows geometrically, by a factor ``exp(slope)`` per cell,
  with ``slope = min(ln(max_growth), (cell_size - wall_cell_size) / refinement_width)``:
  the cell width grows linearly with the distance, reaching ``cell_size`` after another
  ``refinement_width`` (or sooner, if that would need a growth above ``max_growth``);
* ``cell_size`` beyond that, up to the centre line (the total is rounded up to whole
  cells by shrinking the graded and bulk part uniformly, so no cell is wider than
  ``cell_size`` and no growth factor exceeds ``max_growth``);
* a node exactly at every one of ``aligned`` (distances from the wall): the nearest node
  is moved there and the move is spread linearly over ``window`` cells on either side,
  so the cell widths there change by at most ``1/(2 window)`` (12.5 % for the default),
  and nowhere else. Only an aligned distance less than about a cell from the wall, the
  centre line or another aligned distance makes a narrow cell: a node is inserted there
  and the cells around it keep their widths.

The construction works on the continuous cell count ``N(d) = integral_0^d ds / size(s)``
of the target size ``size(s)``: nodes sit where a piecewise linear remap of ``N`` takes
integer values, the remap's knots being the exact end of the fine zone, the centre line
and the aligned distances.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

# Largest ratio of the widths of neighbouring cells in the graded part.
MAX_GROWTH = 1.2
# Cells on either side of an aligned node over which its move is spread.
ALIGN_WINDOW = 4


class _CellCount:
    """``N(d)`` and its inverse for the size ``w`` up to ``r0``, ``w + g (d - r0)`` up to
    ``cell``, ``cell`` beyond."""

    def __init__(self, w: float, cell: float, r0: float, slope: float):
        self.w, self.cell, self.r0, self.g = w, cell, r0, slope
        self.ramp = (cell - w) / slope if cell > w else 0.0  # length of the graded part
        self.n0 = r0 / w
        self.n1 = self.n0 + (math.log(cell / w) / slope if cell > w else 0.0)

    def count(self, d: np.ndarray) -> np.ndarray:
        d = np.asarray(d, dtype=float)
        w, g, r0, r1 = self.w, self.g, self.r0, self.r0 + self.ramp
        out = d / w
        if self.ramp > 0:
            ramp = (d > r0) & (d <= r1)
            out = np.where(ramp, self.n0 + np.log1p(g * np.maximum(d - r0, 0.0) / w) / g, out)
        return np.where(d > r1, self.n1 + (d - r1) / self.cell, out)

    def distance(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        w, g, r0, r1 = self.w, self.g, self.r0, self.r0 + self.ramp
        out = t * w
        if self.ramp > 0:
            ramp = (t > self.n0) & (t <= self.n1)
            out = np.where(ramp, r0 + w * np.expm1(g * np.maximum(t - self.n0, 0.0)) / g, out)
        return np.where(t > self.n1, r1 + (t - self.n1) * self.cell, out)


def _aligned_knots(u: np.ndarray, n: int, window: int
                   ) -> tuple[list[float], list[float], list[int], int]:
    """Knots (u, v) of the monotone piecewise linear remap ``v(u)`` whose integer values
    are the node indices, sending each ``u[i]`` (sorted, in (0, n)) to an integer.

    Each aligned node takes the nearest index (a move of at most half a cell), spread
    over ``window`` cells on either side by identity anchors. If that index is taken (by
    the wall or the previous aligned node: they are less than about a cell apart), a node
    is inserted instead, so the cell between them is narrow but no other cell changes;
    likewise at the centre line. Returns the knots, the aligned nodes' indices and the
    final number of cells.
    """
    fixed = [(0.0, 0.0)]
    shift_after = [0]  # offset v - u between this fixed knot and the next one
    k: list[int] = []
    extra = 0
    for ui in u:
        ki = int(round(ui)) + extra
        if ki <= (k[-1] if k else 0):
            ki = (k[-1] if k else 0) + 1
            extra = ki - int(round(ui))
        k.append(ki)
        fixed.append((float(ui), float(ki)))
        shift_after.append(extra)
    n_final = n + extra
    if k and k[-1] >= n_final:
        n_final = k[-1] + 1
    fixed.append((float(n), float(n_final)))
    aligned = [False] + [True] * len(k) + [False]

    xs, ys = [0.0], [0.0]
    for i in range(len(fixed) - 1):
        (ua, va), (ub, vb), e = fixed[i], fixed[i + 1], shift_after[i]
        anchors = []
        if aligned[i]:
            anchors.append((ua + window, ua + window + e))
        if aligned[i + 1]:
            anchors.append((ub - window, ub - window + e))
        ok = all(ua < p < ub and va < q < vb for p, q in anchors) and (
            len(anchors) < 2 or anchors[0][0] < anchors[1][0]
        )
        for p, q in anchors if ok else ():
            xs.append(p)
            ys.append(q)
        xs.append(ub)
        ys.append(vb)
    return xs, ys, k, n_final


def wall_graded_nodes(
    half_width: float,
    cell_size: float,
    wall_cell_size: float,
    refinement_width: float,
    aligned: Sequence[float] = (),
    *,
    max_growth: float = MAX_GROWTH,
    window: int = ALIGN_WINDOW,
) -> np.ndarray:
    """Distances from the wall ``0 = d_0 < d_1 < ... < d_n = half_width`` of the nodes
    (see the module docstring). ``aligned``: distances in ``(0, half_width)`` that must be
    nodes exactly (values at 0 or ``half_width`` are nodes anyway)."""
    w, c, b = float(wall_cell_size), float(cell_size), float(half_width)
    n_fine = max(1, math.ceil(refinement_width / w - 1e-9))
    slope = min(math.log(max_growth), (c - w) / refinement_width) if c > w else 1.0
    count = _CellCount(w, c, n_fine * w, slope)

    # base remap T: continuous count -> node index (exact identity over the fine zone)
    total = float(count.count(b)) if n_fine * w < b else b / w
    rest = total - n_fine
    if n_fine * w >= b * (1 - 1e-12) or rest < 0.5:
        n = max(1, math.ceil(total - 1e-9))
        t_knots, u_knots = [0.0, total], [0.0, float(n)]
    else:
        n = n_fine + math.ceil(rest - 1e-9)
        t_knots, u_knots = [0.0, float(n_fine), total], [0.0, float(n_fine), float(n)]

    tol = 1e-12 * b
    targets = np.unique(np.asarray([a for a in aligned if tol < a < b - tol], dtype=float))
    if len(targets):
        # merge targets closer than the tolerance
        targets = targets[np.concatenate([[True], np.diff(targets) > tol])]
    u = np.interp(count.count(targets), t_knots, u_knots) if len(targets) else np.empty(0)
    if len(targets):
        v_x, v_y, k, n = _aligned_knots(u, n, window)
    else:
        v_x, v_y, k = [0.0, float(n)], [0.0, float(n)], []

    j = np.arange(n + 1, dtype=float)
    u_of_j = np.interp(j, v_y, v_x)
    t_of_j = np.interp(u_of_j, u_knots, t_knots)
    d = count.distance(t_of_j)
    d[0], d[-1] = 0.0, b
    d[k] = targets
    if not (np.all(np.diff(v_x) > 0) and np.all(np.diff(v_y) > 0) and np.all(np.diff(d) > 0)):
        raise RuntimeError("internal error: graded chute nodes are not increasing")
    return d


def full_width_nodes(distances: np.ndarray, half_width: float, symmetry: bool) -> np.ndarray:
    """x coordinates (increasing) of the nodes of a half chute ``0 <= x <= half_width``
    with the wall at ``x = half_width``, or of the full chute (exact mirror) if not
    ``symmetry``."""
    x = half_width - distances[::-1]
    x[0] = 0.0
    return x if symmetry else np.concatenate([-x[:0:-1], x])
