"""Plane geometry shared by the scene builder and the controller, and image-mask bounds
shared by perception and the features (numpy only, no Drake here)."""

from __future__ import annotations

import numpy as np


def convex_hull(xy: np.ndarray) -> np.ndarray:
    """(M, 2) the convex hull of the points ``xy`` (N, 2), counter-clockwise, without
    collinear points (Andrew's monotone chain); fewer than 3 distinct points come back as
    they are, sorted."""
    pts = np.unique(np.asarray(xy, float).reshape(-1, 2), axis=0)  # sorted by x, then y
    if len(pts) < 3:
        return pts

    def half(points):
        out: list = []
        for p in points:
            while len(out) >= 2:
                o, a = out[-2], out[-1]
                if (a[0] - o[0]) * (p[1] - o[1]) - (a[1] - o[1]) * (p[0] - o[0]) > 0:
                    break
                out.pop()
            out.append(p)
        return out[:-1]

    return np.array(half(pts) + half(pts[::-1]))


def mask_bounds(mask: np.ndarray) -> tuple[int, int, int, int]:
    """(r0, r1, c0, c1), half-open: the rows and columns that hold a 2-D mask's pixels
    ((0, 0, 0, 0) when it has none). Reads the mask's row and column projections only."""
    rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
    if len(rows) == 0:
        return 0, 0, 0, 0
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


__all__ = ["convex_hull", "mask_bounds"]
