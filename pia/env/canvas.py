"""A small NumPy rasteriser: filled polygons by the nonzero winding rule, anti-aliased by
supersampling, on an RGB image. No Python loop runs over pixels or edges.

Polygons are given as directed edges (E, 2, 2) [start, end] in pixel coordinates
(u = column, v = row, pixel (r, c) has its centre at (c + 0.5, r + 0.5)). Any union of closed
rings can be passed at once: the winding numbers add up, so a region is painted where the
sum is nonzero. A strip between two closed polylines is `ring(a) + reversed ring(b)`, and two
overlapping parts of one strip (a self-crossing track) stay filled.

Winding by scanlines: each edge that crosses the centre line of row r adds +-1 at the first
pixel centre right of the crossing; a cumulative sum along the row then gives every pixel's
winding number (the number of edges crossed towards -u, counted with direction).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SUPERSAMPLE = 2
"""Sub-pixels per pixel edge: coverage takes 5 levels (0, 1/4, ..., 1) at 2."""


def ring_edges(ring_xy: np.ndarray) -> np.ndarray:
    """Edges (..., V, 2, 2) of closed rings (..., V, 2): vertex i to vertex i + 1 (mod V)."""
    return np.stack([ring_xy, np.roll(ring_xy, -1, axis=-2)], axis=-2)


def strip_edges(a_xy: np.ndarray, b_xy: np.ndarray) -> np.ndarray:
    """Edges (2M, 2, 2) of the closed strip between closed polylines a (M, 2) and b (M, 2):
    the union of the quads (a_i, a_i+1, b_i+1, b_i), all of one orientation."""
    return np.concatenate([ring_edges(a_xy), ring_edges(b_xy[::-1])])


def winding(edges_uv: np.ndarray, height: int, width: int) -> np.ndarray:
    """(height, width) int8 winding number of each pixel centre for edges (E, 2, 2) in pixels.

    A crossing counts on rows whose centre v lies in [min(v0, v1), max(v0, v1)) (half-open,
    so a vertex shared by two edges is counted once); horizontal edges never count. An edge
    going down the image (v increasing) counts +1, so a ring anticlockwise on screen is -1.
    """
    p, q = edges_uv[:, 0], edges_uv[:, 1]  # (E, 2) each
    v_lo, v_hi = np.minimum(p[:, 1], q[:, 1]), np.maximum(p[:, 1], q[:, 1])
    r_lo = np.clip(np.ceil(v_lo - 0.5), 0, height).astype(np.int64)
    r_hi = np.clip(np.ceil(v_hi - 0.5), 0, height).astype(np.int64)  # exclusive
    rows_per_edge = np.maximum(r_hi - r_lo, 0)  # (E,)
    total = int(rows_per_edge.sum())
    acc_shape = (height, width + 1)
    if total == 0:
        return np.zeros((height, width), np.int8)
    edge = np.repeat(np.arange(len(p)), rows_per_edge)  # (X,) one entry per crossing
    first = np.cumsum(rows_per_edge) - rows_per_edge
    row = r_lo[edge] + (np.arange(total) - first[edge])  # (X,)
    pe, qe = p[edge], q[edge]
    t = (row + 0.5 - pe[:, 1]) / (qe[:, 1] - pe[:, 1])
    u = pe[:, 0] + t * (qe[:, 0] - pe[:, 0])
    col = np.clip(np.floor(u + 0.5), 0, width).astype(np.int64)  # first centre right of u
    # Accumulate column-major (col, row) in int8: a cumulative sum down axis 0 runs on whole
    # contiguous rows, 2x faster than along axis 1; windings stay far inside int8.
    acc = np.zeros(acc_shape[::-1], np.int8)
    np.add.at(acc, (col, row), np.where(qe[:, 1] > pe[:, 1], 1, -1).astype(np.int8))
    return np.cumsum(acc, axis=0, out=acc)[:width].T


@dataclass(frozen=True)
class View:
    """A north-up window on the world: image column 0 at `x0_m`, row 0 at `y1_m` (top)."""

    x0_m: float
    """World x of the left image edge, m."""
    y1_m: float
    """World y of the top image edge, m."""
    px_per_m: float
    """Pixels per metre."""
    height: int
    width: int

    @classmethod
    def centred(cls, centre_xy: np.ndarray, span_m: float, size_px: int) -> View:
        """A square view of `span_m` metres around `centre_xy` (2,), size_px pixels wide."""
        x0, y1 = float(centre_xy[0]) - 0.5 * span_m, float(centre_xy[1]) + 0.5 * span_m
        return cls(x0, y1, size_px / span_m, size_px, size_px)

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) world metres -> (..., 2) pixel (u, v); v grows downwards."""
        u = (xy[..., 0] - self.x0_m) * self.px_per_m
        v = (self.y1_m - xy[..., 1]) * self.px_per_m
        return np.stack([u, v], axis=-1)


class Canvas:
    """An RGB float image (height, width, 3) in [0, 255] that polygons are painted onto."""

    def __init__(self, view: View, background_rgb: tuple[int, int, int]):
        self.view = view
        self.rgb = np.empty((view.height, view.width, 3), np.float32)
        self.rgb[...] = background_rgb

    def fill(self, edges_xy: np.ndarray, rgb: tuple[int, int, int]) -> None:
        """Paint the nonzero-winding region of world edges (E, 2, 2), blending the colour by
        the covered fraction of each pixel (SUPERSAMPLE^2 samples)."""
        if len(edges_xy) == 0:
            return
        uv = self.view.to_px(np.asarray(edges_xy, np.float64))  # (E, 2, 2)
        h, w = self.view.height, self.view.width
        # Only the rows and columns the polygons can touch (a car is a few pixels).
        lo = np.floor(uv.reshape(-1, 2).min(axis=0)).astype(int)
        hi = np.ceil(uv.reshape(-1, 2).max(axis=0)).astype(int)
        c0, r0 = max(lo[0], 0), max(lo[1], 0)
        c1, r1 = min(hi[0], w), min(hi[1], h)
        if c1 <= c0 or r1 <= r0:
            return
        k = SUPERSAMPLE
        sub = (uv - np.array([c0, r0])) * k
        inside = (winding(sub, (r1 - r0) * k, (c1 - c0) * k) != 0).view(np.uint8)
        # Mean over each k x k block by strided sums (a reshape-mean is ~10x slower here).
        hits = sum(inside[i::k, j::k] for i in range(k) for j in range(k))
        cover = hits.astype(np.float32) * np.float32(1.0 / (k * k))
        patch = self.rgb[r0:r1, c0:c1]
        step = np.subtract(np.asarray(rgb, np.float32), patch)  # in place below: no temporaries
        np.multiply(step, cover[..., None], out=step)
        patch += step

    def image(self) -> np.ndarray:
        """(height, width, 3) uint8."""
        return np.rint(np.clip(self.rgb, 0.0, 255.0)).astype(np.uint8)
