"""Grasp points moved onto the surface the camera sees (a refinement after the vote).

The features place the thumb and the index tip from offsets learned on demonstrations; on a
real frame the pair can sit a few centimetres in front of the object or sunk into it, along
the line between the two tips (the depth along the grasp is what a single view's features
place least well). ``touch_surface`` slides the whole grasp (both tips and the hand frame)
along that line until the front tip, the one nearer the camera, lies on the observed
surface where the line enters the object: the grasp's direction, width and the hand's place
relative to the tips stay as the features voted. Where the line does not enter the object
within ``ContactConfig.max_shift`` the grasp is left as it was.

Everything is in the camera frame C (m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_hiergrasp.features.plausibility import behind_surface, height_above


@dataclass(frozen=True)
class ContactConfig:
    """How far and how finely ``touch_surface`` looks along the grasp line (m)."""

    max_shift: float = 0.04
    """The grasp moves at most this far; farther, it is left as it was."""
    step: float = 0.002
    """Spacing of the samples along the line."""
    silhouette: bool = True
    """Whether the line may also enter where it passes behind the object's silhouette (the
    front tip then sits at the silhouette's edge), not only through its seen surface."""


DEFAULT_CONTACT: ContactConfig | None = None
"""The contact step as ``grasp_in_scene``, ``hiergrasp predict`` and the real-frame
benchmark run it by default: off. Once the anchoring moves a single object's tips all the
way onto its extent (``features.anchoring``), the step no longer made grasps plausible
(development real sources: 10 of 11 boxes and 9 of 9 cylinders with and without it) but
moved them with the resolution: where the thumb-index line grazes a seen face the entry it
finds jumps (half-resolution shift max 1.09 cm with the step, 0.77 without; the yellow
cups 0.4 cm). ``ContactConfig()`` turns it on."""


@dataclass(frozen=True)
class Contact:
    """What ``touch_surface`` did."""

    points_C: dict[str, np.ndarray]
    shift: float
    """How far the grasp moved along the line from the front tip to the back tip (m; 0
    when it was left as it was)."""
    moved: bool


def touch_surface(
    points_C: dict[str, np.ndarray],
    depth: np.ndarray,
    K: np.ndarray,
    object_mask: np.ndarray,
    plane_C: np.ndarray,
    config: ContactConfig | None = None,
) -> Contact:
    """Slides the grasp along its thumb-index line until the front tip lies where the
    line enters the object's observed surface (above the table): the entry nearest the
    front tip within ``config.max_shift``; see the module docstring."""
    config = config or ContactConfig()
    p_T, p_I = points_C["thumb_tip"], points_C["index_tip"]
    width = float(np.linalg.norm(p_I - p_T))
    if width < 1e-6:
        return Contact(dict(points_C), 0.0, False)
    front, back = (p_T, p_I) if np.linalg.norm(p_T) <= np.linalg.norm(p_I) else (p_I, p_T)
    d = (back - front) / width
    s = np.arange(-config.max_shift, config.max_shift + config.step / 2, config.step)
    line = front[None] + s[:, None] * d[None]
    g = behind_surface(line, depth, K, object_mask)
    g[height_above(plane_C, line) <= 0] = np.nan
    # Entries: a sample in front of the surface (or, with ``silhouette``, off the object)
    # followed by one behind it; the crossing is interpolated where both see the object.
    before = (g[:-1] <= 0) | (config.silhouette & np.isnan(g[:-1]))
    entries = np.nonzero(before & (g[1:] > 0))[0]
    if len(entries) == 0:
        return Contact(dict(points_C), 0.0, False)
    crossing = [
        s[k] + config.step * (-g[k]) / (g[k + 1] - g[k]) if np.isfinite(g[k]) else s[k + 1]
        for k in entries
    ]
    shift = float(min(crossing, key=abs))
    moved = {name: p + shift * d for name, p in points_C.items()}
    return Contact(moved, shift, True)
