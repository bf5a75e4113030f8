"""Plane geometry shared by the scene builder and the controller (no Drake here)."""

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


__all__ = ["convex_hull"]
