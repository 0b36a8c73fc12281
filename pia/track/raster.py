"""A uniform grid over the track that makes the global (hint-free) projection O(1).

Each cell centre within `band_m` of the track stores its Frenet arclength s (the start of
the Newton search for any point in that cell) and its clearance, the signed distance to the
nearer border along the normal, min(w_left(s) - d, w_right(s) + d) (positive inside).
Where two parts of the track share a cell (a self-crossing), the inside one is kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pia.track.curves import ClosedCurve

OUTSIDE_M = -10.0  # clearance stored in cells beyond the band: "outside by at least this"


@dataclass(frozen=True, eq=False)
class ClearanceGrid:
    """Clearance (H, W) and Frenet s (H, W) on cells of `cell_m` starting at `origin_xy`."""

    origin_xy: np.ndarray
    """(2,) world position of the centre of cell (0, 0), metres."""
    cell_m: float
    """Cell edge length, metres."""
    clearance_m: np.ndarray
    """(H, W) signed distance to the nearer border, positive inside, OUTSIDE_M far away."""
    s_m: np.ndarray
    """(H, W) centerline arclength of the cell centre, NaN beyond the band."""

    @classmethod
    def build(
        cls,
        centerline: ClosedCurve,
        width_left_m: np.ndarray,
        width_right_m: np.ndarray,
        cell_m: float = 1.0,
        band_m: float = 6.0,
    ) -> ClearanceGrid:
        """Rasterise the track (plus band_m outside each border) by sweeping Frenet samples."""
        wmax = float(max(width_left_m.max(), width_right_m.max())) + band_m
        lo = centerline.xy.min(axis=0) - wmax - 2 * cell_m
        hi = centerline.xy.max(axis=0) + wmax + 2 * cell_m
        shape = tuple((np.ceil((hi - lo) / cell_m)).astype(int)[::-1] + 1)  # (H, W)
        step_m = 0.35 * cell_m
        s = np.arange(0.0, centerline.length_m, step_m)  # (S,)
        wl = np.interp(s, centerline.s_m, width_left_m, period=centerline.length_m)
        wr = np.interp(s, centerline.s_m, width_right_m, period=centerline.length_m)
        frac = np.arange(0.0, 1.0 + 1e-9, step_m / (2.0 * wmax))  # (D,) sweep the band in d
        d = -(wr[:, None] + band_m) + frac[None, :] * (wl + wr + 2 * band_m)[:, None]  # (S, D)
        h = centerline.heading_at(s)
        c = centerline.point_at(s)
        px = c[:, 0, None] - np.sin(h)[:, None] * d
        py = c[:, 1, None] + np.cos(h)[:, None] * d
        col = np.rint((px - lo[0]) / cell_m).astype(np.int64).ravel()
        row = np.rint((py - lo[1]) / cell_m).astype(np.int64).ravel()
        s_block = np.repeat(np.floor(s / 25.0).astype(np.int64), d.shape[1])
        key = (row * shape[1] + col) * (int(centerline.length_m / 25.0) + 2) + s_block
        key, first = np.unique(key, return_index=True)
        cell_id = row.ravel()[first] * shape[1] + col.ravel()[first]
        s0 = np.repeat(s, d.shape[1])[first]
        centre = np.stack(
            [lo[0] + (cell_id % shape[1]) * cell_m, lo[1] + (cell_id // shape[1]) * cell_m], axis=1
        )
        s_cell, d_cell = centerline.locate(centre, s0, iterations=3)
        wl_c = np.interp(s_cell, centerline.s_m, width_left_m, period=centerline.length_m)
        wr_c = np.interp(s_cell, centerline.s_m, width_right_m, period=centerline.length_m)
        clear = np.minimum(wl_c - d_cell, wr_c + d_cell)
        # Where two parts of the track share a cell (a self-crossing), keep the inside one.
        order = np.lexsort((-clear, cell_id))
        keep = order[np.r_[True, cell_id[order][1:] != cell_id[order][:-1]]]
        clearance = np.full(shape[0] * shape[1], OUTSIDE_M, dtype=np.float64)
        s_grid = np.full(shape[0] * shape[1], np.nan)
        clearance[cell_id[keep]] = np.maximum(clear[keep], OUTSIDE_M)
        s_grid[cell_id[keep]] = s_cell[keep]
        clearance = clearance.reshape(shape)
        s_grid = s_grid.reshape(shape)
        for arr in (clearance, s_grid, lo):
            arr.setflags(write=False)
        return cls(lo, float(cell_m), clearance, s_grid)

    def _cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Lower-left cell (row, col) of the bilinear stencil and the fractions within it."""
        u = (xy[..., 0] - self.origin_xy[0]) / self.cell_m
        v = (xy[..., 1] - self.origin_xy[1]) / self.cell_m
        h, w = self.clearance_m.shape
        u = np.clip(u, 0.0, w - 1.000001)
        v = np.clip(v, 0.0, h - 1.000001)
        col = u.astype(np.int64)
        row = v.astype(np.int64)
        return row, col, u - col, v - row

    def s_hint(self, xy: np.ndarray) -> np.ndarray:
        """(...,) arclength of the nearest cell centre, NaN beyond the band."""
        row, col, fu, fv = self._cells(xy)
        row = row + (fv > 0.5)
        col = col + (fu > 0.5)
        return self.s_m[row, col]
