"""Single-path back-propagation through the masked CNN (paper Section IV-A).

For a conv-5 filter, the max unit of its (masked) activation map is back-propagated alone to
conv-4; the max gradient unit of a conv-4 filter alone to conv-3; and a feature's lowest unit
alone to the image, whose gradient map locates the feature: the gradient-weighted mean of
the 3D points seen by the crop's pixels.

``Tracer`` is the fast path: one forward pass is kept (its intermediate maps) and re-used by
every back-propagation, each unit is back-propagated through only the window of each layer
that its receptive field and the object mask cover (``drake_hiergrasp.features.windowed``,
exact: the gradient is zero elsewhere), and results are memoised per unit. Backbones that
``windowed`` does not know fall back to autograd on the sub-network between the two layers
and on one kept forward graph. ``reference_trace`` is the plain implementation (a full
forward and backward per step) kept to test the fast path against.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from drake_hiergrasp.errors import LearningError
from drake_hiergrasp.features import windowed
from drake_hiergrasp.perception.backbones import Backbone
from drake_hiergrasp.perception.masked_cnn import Perception, PerceptionConfig, perceive

Unit = tuple[int, int]  # (row, col) in a layer's map

LOCATE_BY = ("mean", "peak", "top", "edge", "corner", "outline")
"""Where in its gradient map a feature is located (``LocateRule.by``)."""


@dataclass(frozen=True)
class LocateRule:
    """How a feature's gradient map on the image becomes one point (paper Section IV-A
    takes the gradient-weighted mean of the pixels; the other rules are this project's
    variants, aimed at features that mark a box's edges and corners rather than the middle
    of the gradient mass).

    - 'mean': the gradient-weighted mean of the in-mask pixels' 3D points (the paper).
    - 'peak': the 3D point of the pixel where the gradient map, smoothed with a Gaussian
      of ``peak_sigma_px``, is largest (the gradient's extremum).
    - 'top': the weighted mean over the strongest pixels only, those holding the top
      ``top_fraction`` of the in-mask pixels with a positive gradient.
    - 'edge': the weighted mean over the pixels on the object's edges only: within
      ``edge_px`` crop pixels of the mask's boundary (the silhouette) or of a crease where
      the surface normal turns by more than ``crease_deg``; the plain mean where the
      gradient has no mass on an edge.
    - 'corner': the paper's mean, moved in the table's plane to the nearest corner of the
      object's footprint (the smallest rectangle around its points seen from above, the
      ``footprint``), its height above the table kept: a box's corner, whatever the box's
      size.
    - 'outline': as 'corner', to the nearest point of the footprint's outline (an edge).
    """

    by: str = "mean"
    top_fraction: float = 0.05
    """Share of the in-mask pixels with a positive gradient that 'top' keeps (0..1]."""
    peak_sigma_px: float = 2.0
    """Smoothing of the gradient map before 'peak' takes its maximum (crop pixels)."""
    edge_px: int = 3
    """Half width of the band around silhouettes and creases that 'edge' keeps (crop
    pixels)."""
    crease_deg: float = 35.0
    """Turn of the surface normal (degrees) that makes a crease for 'edge'."""

    def __post_init__(self):
        if self.by not in LOCATE_BY:
            raise LearningError(f"locate_by {self.by!r} is not one of {', '.join(LOCATE_BY)}")
        if not 0 < self.top_fraction <= 1:
            raise LearningError(f"locate_top_fraction must be in (0, 1], got {self.top_fraction}")


@dataclass
class Located:
    """A feature found in a frame."""

    response: float
    """Max gradient (or activation, for conv-5 alone) of the feature's lowest filter."""
    unit: Unit
    """That max unit's position in its layer."""
    p_C: np.ndarray | None
    """3D position in the camera frame (None: it could not be mapped to the point cloud)."""
    uv: np.ndarray | None = None
    """Mean response location in frame pixels (u, v)."""


def _argmax2d(a: torch.Tensor) -> tuple[Unit, float]:
    flat = int(torch.argmax(a))
    w = a.shape[-1]
    return (flat // w, flat % w), float(a.reshape(-1)[flat])


PARENT_UNITS = ("max", "consensus")
"""``FeatureConfig.parent_unit``: where a hierarchical feature's conv-5 parent is."""


CONSENSUS_EPS = 1e-3
"""Added to each conv-5 map (divided by its own maximum) inside the log that
``consensus_unit`` averages: the same form and value as learning's ranking of gradients
(``FeatureConfig.eps``), so that a filter silent at a unit vetoes it without zeroing the
whole weight."""
CONSENSUS_OWN = 0.5
"""The least share of its own maximum a parent filter must respond with where
``consensus_unit`` starts its path: where the parent is weak, its conv-4 and conv-3
children often do not fire at all."""


def consensus_unit(a5: torch.Tensor, f5: int, consensus: Sequence[int]) -> tuple[Unit, float]:
    """The unit where conv-5 filter ``f5``'s path starts, given the conv-5 filters
    ``consensus`` of a model (``FeatureConfig.parent_unit`` 'consensus'), and ``f5``'s
    response there: of the units where ``f5`` responds with at least ``CONSENSUS_OWN`` of
    its maximum (in ``a5``, the masked conv-5 maps, (C, h, w)), the one where ``f5``'s
    response weighted by the agreement of ``consensus`` is strongest. The agreement is the
    geometric mean over ``consensus`` of each filter's map divided by its own maximum (plus
    ``CONSENSUS_EPS``): a unit where every one of the model's filters responds outweighs one
    where some respond strongly and another not at all (a distractor that looks like part
    of the object). Without ``consensus``: ``f5``'s strongest unit (the paper)."""
    if not consensus:
        return _argmax2d(a5[f5])
    maps = torch.stack([a5[f] / a5[f].max().clamp(min=1e-12) for f in consensus])
    agreement = torch.log(maps.clamp(min=0) + CONSENSUS_EPS).mean(0).exp()
    own = a5[f5] >= CONSENSUS_OWN * a5[f5].max()
    unit, _ = _argmax2d(a5[f5] * agreement * own)
    return unit, float(a5[f5][unit])


class Tracer:
    """Traces hierarchical features on one perceived frame (memoised)."""

    def __init__(
        self,
        backbone: Backbone,
        perception: Perception,
        gate: bool = True,
        locate_at: str = "image",
        rule: LocateRule | None = None,
        also: tuple[LocateRule, ...] = (),
    ):
        """``locate_at``: 'image' (the paper: back-propagate to the input pixels) or the
        name of an early stage whose units' receptive-field centres carry the gradient
        weights (a cheaper back-propagation; see ``benchmarks/bench_features.py``).
        ``rule``: where in the gradient map a feature is located (``LocateRule``; default
        the paper's weighted mean). ``also``: more rules whose locations are memoised
        alongside, from the same gradient maps, so that ``use_rule`` can switch to one of
        them without tracing again (an ablation's shortcut)."""
        self.net = backbone
        self.rule = rule or LocateRule()
        self.rules = tuple(dict.fromkeys((self.rule, *also)))
        if locate_at != "image" and locate_at not in backbone.stage_names:
            raise LearningError(
                f"locate_at {locate_at!r} is not a layer of {backbone.name}; use 'image' or "
                f"one of {', '.join(backbone.stage_names)}"
            )
        self.locate_stage = -1 if locate_at == "image" else backbone.stage_names.index(locate_at)
        self.p = perception
        self.i3, self.i4, self.i5 = backbone.role_indices
        self.a = perception.activations
        self.gate = gate
        self._g4: dict = {}
        self._g3: dict = {}
        self._img: dict = {}
        self._ends: dict = {}
        self._parents: dict = {}
        self._memo: dict = {}
        self._graph = None
        self._windowed = windowed.supports(backbone)
        self._wb: windowed.WindowedBackprop | None = None
        self._wb_top: windowed.WindowedBackprop | None = None
        self._grids: dict = {}

    def use_rule(self, rule: LocateRule) -> None:
        """Locates by ``rule`` from now on; it must be one of ``rules`` (the memo holds
        those only)."""
        if rule not in self.rules:
            raise LearningError(f"{rule} is not one of this tracer's rules {self.rules}")
        self.rule = rule

    def memo(self, key, compute: Callable, *args):
        """``compute(*args)``, memoised under ``key``: for values of this frame that do not
        depend on which other frames they are combined with (learning's per-record filter
        scores, re-used by every cross-validation fold the record is in)."""
        if key not in self._memo:
            self._memo[key] = compute(*args)
        return self._memo[key]

    # -- layer-to-layer gradients ---------------------------------------------------------
    def conv5_max(self, f5: int) -> tuple[Unit, float]:
        """Max unit of conv-5 filter f5 (the map is already masked)."""
        return _argmax2d(self.a[self.i5][0, f5])

    def parent_unit(self, f5: int, consensus: tuple[int, ...] = ()) -> tuple[Unit, float]:
        """Where conv-5 filter f5's paths start (``consensus_unit``; memoised): its max unit
        without ``consensus``."""
        if not consensus:
            return self.conv5_max(f5)
        key = (f5, consensus)
        if key not in self._parents:
            self._parents[key] = consensus_unit(self.a[self.i5][0], f5, consensus)
        return self._parents[key]

    def _engine(self) -> windowed.WindowedBackprop:
        """The kept forward pass for windowed back-propagation (built on first use)."""
        if self._wb is None:
            self._wb = windowed.WindowedBackprop(self.net, self.p.x, self.p.mask, self.i5)
        return self._wb

    def _top_engine(self) -> windowed.WindowedBackprop:
        """The kept forward pass above conv-3 only (enough for layer-to-layer gradients;
        re-run from the perceiver's conv-3 activations, which is cheap)."""
        if self._wb is not None:
            return self._wb
        if self._wb_top is None:
            self._wb_top = windowed.WindowedBackprop(
                self.net, self.a[self.i3], self.p.mask, self.i5, start=self.i3 + 1
            )
        return self._wb_top

    def _local_grad(self, lower: int, upper: int, f: int, unit: Unit) -> torch.Tensor:
        """d a_upper[f, unit] / d a_lower, computed on the stages between them only."""
        if self._windowed:
            g, box = self._top_engine().unit_grads(upper, [f], unit, to=lower)
            full = torch.zeros(self.a[lower].shape[1:])
            full[:, box[0] : box[1], box[2] : box[3]] = g[0]
            if self.gate:  # dead or masked units carry no signal: skip them
                full = full * (self.a[lower][0] > 0)
            return full
        leaf = self.a[lower].detach().clone().requires_grad_(True)
        out = self.net.forward_stages(leaf, self.p.mask, start=lower + 1, upto=upper)[upper]
        (g,) = torch.autograd.grad(out[0, f, unit[0], unit[1]], leaf)
        if self.gate:  # dead or masked units carry no signal: skip them
            g = g * (self.a[lower] > 0)
        return g[0]

    def grad4(self, f5: int, consensus: tuple[int, ...] = ()) -> torch.Tensor:
        """G4 = d a5 / d conv-4 at conv-5 filter f5's path start (``parent_unit``; its max
        unit without ``consensus``): (C4, h, w)."""
        unit, _ = self.parent_unit(f5, consensus)
        key = (f5, unit)
        if key not in self._g4:
            self._g4[key] = self._local_grad(self.i4, self.i5, f5, unit)
        return self._g4[key]

    def conv4_max(self, f5: int, f4: int, consensus: tuple[int, ...] = ()) -> tuple[Unit, float]:
        """g4max: the max gradient unit of conv-4 filter f4 in G4 of f5."""
        return _argmax2d(self.grad4(f5, consensus)[f4])

    def grad3(self, f5: int, f4: int, consensus: tuple[int, ...] = ()) -> torch.Tensor:
        """G3 = d g4max / d conv-3: (C3, h, w)."""
        unit, _ = self.conv4_max(f5, f4, consensus)
        key = (f4, unit)
        if key not in self._g3:
            self._g3[key] = self._local_grad(self.i3, self.i4, f4, unit)
        return self._g3[key]

    def conv3_max(
        self, f5: int, f4: int, f3: int, consensus: tuple[int, ...] = ()
    ) -> tuple[Unit, float]:
        return _argmax2d(self.grad3(f5, f4, consensus)[f3])

    # -- to the image ---------------------------------------------------------------------
    def _forward_graph(self):
        """One forward pass kept for every back-propagation to the location layer."""
        if self._graph is None:
            k = self.locate_stage
            if k < 0:
                leaf = self.p.x.clone().requires_grad_(True)
                outs = self.net.forward_stages(
                    leaf, self.p.mask, upto=self.i4, keep=(self.i3, self.i4)
                )
            else:
                with torch.no_grad():
                    start = self.net.forward_stages(self.p.x, self.p.mask, upto=k)[k]
                leaf = start.clone().requires_grad_(True)
                outs = self.net.forward_stages(
                    leaf, self.p.mask, start=k + 1, upto=self.i4, keep=(self.i3, self.i4)
                )
            self._graph = (leaf, outs)
        return self._graph

    def saliency(self, stage: int, f: int, unit: Unit) -> np.ndarray:
        """|d a_stage[f, unit] / d (image or location layer)| summed over channels."""
        s, box = self._saliency_window(stage, f, unit)
        if box is None:
            return s
        full = np.zeros(self._location_shape(), dtype=np.float32)
        full[box[0] : box[1], box[2] : box[3]] = s
        return full

    def _location_shape(self) -> tuple[int, int]:
        if self.locate_stage < 0:
            return tuple(self.p.x.shape[-2:])
        return tuple(self._engine().shapes[self.locate_stage][1:])

    def _saliency_window(self, stage: int, f: int, unit: Unit, g_seed=None):
        """The saliency map on a window: (map, box), or (full map, None) from autograd.
        ``g_seed``: (gradient window, box) at ``stage`` instead of a single unit."""
        if self._windowed:
            wb = self._engine()
            if g_seed is None:
                g, box = wb.unit_grads(stage, [f], unit, to=self.locate_stage)
            else:
                g, box = wb.backward(stage, g_seed[0][None], g_seed[1], to=self.locate_stage)
            return g[0].abs().sum(0).numpy(), box
        leaf, outs = self._forward_graph()
        if g_seed is None:
            out, grad_out = outs[stage][0, f, unit[0], unit[1]], None
        else:
            out = outs[stage][0]
            grad_out = torch.zeros(out.shape)
            (r0, r1, c0, c1) = g_seed[1]
            grad_out[:, r0:r1, c0:c1] = g_seed[0]
        (g,) = torch.autograd.grad(out, leaf, grad_outputs=grad_out, retain_graph=True)
        return g[0].abs().sum(0).numpy(), None

    def _locate_window(self, s: np.ndarray, box, response: float, unit: Unit) -> dict:
        """``locate_from_saliency`` on a window of the map (the map is zero outside it),
        by each of ``rules``: {rule: (p_C, uv)} (the memo's entry)."""
        out = {}
        for rule in self.rules:
            if box is None:
                loc = locate_from_saliency(s, self.p, response, unit, self._geometry(), rule)
            else:
                gk = (rule.edge_px, rule.crease_deg) if rule.by == "edge" else None
                gk = "footprint" if rule.by in ("corner", "outline") else gk
                if gk not in self._grids:
                    shape = self._location_shape()
                    self._grids[gk] = _location_grid(self.p, shape, self._geometry(), rule)
                loc = _weighted_location(s, box, self._grids[gk], self.p, response, unit, rule)
            out[rule] = (loc.p_C, loc.uv)
        return out

    def _located(self, key) -> tuple:
        """(p_C, uv) of a memoised location by the current rule."""
        return self._img[key][self.rule]

    def _geometry(self):
        return None if self.locate_stage < 0 else self.net.geometry[self.locate_stage]

    def locate(self, stage: int, f: int, unit: Unit, response: float) -> Located:
        """The feature's 3D position from its gradient map (memoised per unit)."""
        key = (stage, f, unit)
        if key not in self._img:
            s, box = self._saliency_window(stage, f, unit)
            self._img[key] = self._locate_window(s, box, response, unit)
        p_C, uv = self._located(key)
        return Located(response, unit, p_C, uv)

    def locate_conv5(self, f5: int, unit: Unit, value: float) -> Located:
        """Conv-5 units are located through their exact gradient at conv-4 (cheap), which
        is then taken down to the location layer in one more back-propagation."""
        key = ("conv5", f5, unit)
        if key not in self._img:
            g4 = self._local_grad(self.i4, self.i5, f5, unit)
            nz = torch.nonzero(g4.abs().sum(0))
            if nz.numel() == 0:
                self._img[key] = {rule: (None, None) for rule in self.rules}
            else:
                (r0, c0), (r1, c1) = nz.min(0).values.tolist(), (nz.max(0).values + 1).tolist()
                seed = (g4[:, r0:r1, c0:c1], (r0, r1, c0, c1))
                s, box = self._saliency_window(self.i4, None, None, g_seed=seed)
                self._img[key] = self._locate_window(s, box, value, unit)
        p_C, uv = self._located(key)
        return Located(value, unit, p_C, uv)

    def remember(self, entries: dict) -> None:
        """Adds memo entries that ``prefetch`` returned on a copy of this tracer (in a
        worker process), so they need not be located again here."""
        self._img.update(entries)

    def release(self) -> None:
        """Drops the kept forward pass (memory); results stay memoised."""
        self._graph = None
        self._wb = self._wb_top = None

    # -- whole features -------------------------------------------------------------------
    def path_end(
        self, feature: tuple[int, ...], consensus: tuple[int, ...] = ()
    ) -> tuple[int, int, Unit, float]:
        """Where a hierarchical feature's single path ends: (stage, filter, unit, response);
        the response is 0 where the path dies (no positive response). The path starts at
        its conv-5 parent's ``parent_unit`` (``consensus``: a model's conv-5 filters).
        Memoised."""
        key = (feature, consensus)
        end = self._ends.get(key)
        if end is None:
            end = self._ends[key] = self._path_end(feature, consensus)
        return end

    def _path_end(self, feature: tuple[int, ...], consensus: tuple[int, ...]):
        f5 = feature[0]
        unit, value = self.parent_unit(f5, consensus)
        if value <= 0:
            return self.i5, f5, unit, 0.0
        stage, f = self.i5, f5
        if len(feature) >= 2:
            unit, value = self.conv4_max(f5, feature[1], consensus)
            stage, f = self.i4, feature[1]
        if len(feature) == 3:
            unit, value = self.conv3_max(f5, feature[1], feature[2], consensus)
            stage, f = self.i3, feature[2]
        return stage, f, unit, max(value, 0.0)

    def filter_end(self, stage: int, f: int) -> tuple[int, int, Unit, float]:
        """An individual filter's max activation unit: (stage, filter, unit, response)."""
        unit, value = _argmax2d(self.a[stage][0, f])
        return stage, f, unit, max(value, 0.0)

    def feature_end(
        self, feature: tuple[int, ...], consensus: tuple[int, ...] = ()
    ) -> tuple[int, int, Unit, float]:
        """``path_end`` of a hierarchical feature (from its parent's ``parent_unit``), or
        ``filter_end`` of an individual filter's key (-layer, filter), as ``GraspModel``
        stores them."""
        if feature[0] < 0:
            stage = {-5: self.i5, -4: self.i4, -3: self.i3}[feature[0]]
            return self.filter_end(stage, feature[1])
        return self.path_end(feature, consensus)

    def locate_end(self, end: tuple[int, int, Unit, float]) -> Located:
        """Locates a path end (``path_end`` / ``filter_end``; memoised)."""
        stage, f, unit, value = end
        if value <= 0:
            return Located(0.0, unit, None)
        if stage == self.i5:  # conv-5 alone: back-propagate its max unit
            return self.locate_conv5(f, unit, value)
        return self.locate(stage, f, unit, value)

    def trace(self, feature: tuple[int, ...], locate: bool = True) -> Located:
        """Traces a hierarchical feature (f5,), (f5, f4) or (f5, f4, f3)."""
        end = self.path_end(feature)
        if not locate:
            return Located(end[3], end[2], None)
        return self.locate_end(end)

    def trace_filter(self, stage: int, f: int, locate: bool = True) -> Located:
        """An individual filter (no parent): its own max activation unit (baselines)."""
        end = self.filter_end(stage, f)
        if not locate:
            return Located(end[3], end[2], None)
        return self.locate_end(end)

    def pending(self, ends: list[tuple[int, int, Unit, float]]) -> list:
        """The path ends (``path_end`` / ``filter_end``) whose locations are not memoised."""
        out = {}
        for end in ends:
            stage, f, unit, value = end
            key = ("conv5", f, unit) if stage == self.i5 else (stage, f, unit)
            if value > 0 and key not in self._img:
                out[key] = end
        return list(out.values())

    def prefetch(self, ends: list[tuple[int, int, Unit, float]], batch: int = 16) -> dict:
        """Locates many path ends (``path_end`` / ``filter_end``) at once: those that end
        on the same unit of the same stage are back-propagated together, as one batch
        through the same windows. Results are memoised, as ``locate`` would; returns the
        new memo entries."""
        todo = self.pending(ends)
        new = {}
        groups: dict = {}
        for stage, f, unit, value in todo:
            if stage == self.i5 or not self._windowed:
                self.locate_end((stage, f, unit, value))
                key = ("conv5", f, unit) if stage == self.i5 else (stage, f, unit)
                new[key] = self._img[key]
            else:
                groups.setdefault((stage, unit), []).append(f)
        for (stage, unit), filters in groups.items():
            for i in range(0, len(filters), batch):
                chunk = filters[i : i + batch]
                g, box = self._engine().unit_grads(stage, chunk, unit, to=self.locate_stage)
                sal = g.abs().sum(1).numpy()
                for f, s in zip(chunk, sal):
                    entry = self._locate_window(s, box, 1.0, unit)
                    self._img[(stage, f, unit)] = new[(stage, f, unit)] = entry
        return new


def perceive_and_trace(
    frame,
    backbone: Backbone,
    config: PerceptionConfig | None = None,
    locate_at: str = "image",
    segmentation=None,
    rule: LocateRule | None = None,
) -> Tracer:
    """Perceives ``frame`` (with ``segmentation`` when given) and returns its ``Tracer``,
    which keeps the perceiver's forward pass for its back-propagations (one forward pass
    where ``perceive`` and then ``Tracer`` would run two)."""
    if not windowed.supports(backbone):
        p = perceive(frame, backbone, config, segmentation=segmentation)
        return Tracer(backbone, p, locate_at=locate_at, rule=rule)
    kept = {}

    def forward(x, mask):
        kept["wb"] = windowed.WindowedBackprop(
            backbone, x, mask, backbone.role_indices[2], keep=backbone.role_indices
        )
        return kept["wb"].activations

    p = perceive(frame, backbone, config, segmentation=segmentation, forward=forward)
    tracer = Tracer(backbone, p, locate_at, rule=rule)
    tracer._wb = kept["wb"]
    return tracer


def locate_from_saliency(
    s: np.ndarray,
    p: Perception,
    response: float,
    unit: Unit,
    geometry=None,
    rule: LocateRule | None = None,
) -> Located:
    """The feature's position from its gradient map ``s`` by ``rule`` (default: the
    gradient-weighted mean of the 3D points and pixels inside the mask).

    ``s`` is a map over the crop's pixels, or (with ``geometry``) over a stage's units,
    each standing for the crop pixel at its receptive-field centre.
    """
    h, w = s.shape
    grid = _location_grid(p, (h, w), geometry, rule)
    return _weighted_location(s, (0, h, 0, w), grid, p, response, unit, rule)


def _weighted_location(
    s: np.ndarray, box, grid, p: Perception, response, unit, rule: LocateRule | None = None
) -> Located:
    """The location of the weights ``s`` on ``box`` over ``grid``'s points and pixels:
    their weighted mean, or the variant of ``rule``."""
    pts, valid, cols, rows = grid[:4]
    r0, r1, c0, c1 = box
    if r1 <= r0 or c1 <= c0:
        return Located(response, unit, None)
    wts = s.astype(np.float64) * valid[r0:r1, c0:c1]
    if rule is not None and rule.by in ("peak", "top", "edge"):
        wts = _rule_weights(wts, rule, None if len(grid) < 5 else grid[4][r0:r1, c0:c1])
    total = wts.sum()
    if total <= 0:
        return Located(response, unit, None)
    p_C = np.tensordot(wts, pts[r0:r1, c0:c1], 2) / total
    uv_crop = np.array(
        [(cols[c0:c1] * wts.sum(0)).sum() / total, (rows[r0:r1] * wts.sum(1)).sum() / total]
    )
    if rule is not None and rule.by in ("corner", "outline") and grid[4] is not None:
        p_C = snap_to_footprint(p_C, grid[4], rule.by == "corner")
    return Located(response, unit, p_C, p.crop_to_frame(uv_crop))


def _rule_weights(wts: np.ndarray, rule: LocateRule, edges: np.ndarray | None) -> np.ndarray:
    """The in-mask gradient weights ``wts`` kept by ``rule`` ('peak', 'top' or 'edge')."""
    if rule.by == "peak":
        if not (wts > 0).any():
            return wts
        smooth = cv2.GaussianBlur(wts, (0, 0), rule.peak_sigma_px) * (wts > 0)
        out = np.zeros_like(wts)
        out.flat[int(np.argmax(smooth))] = 1.0
        return out
    if rule.by == "top":
        pos = wts[wts > 0]
        if pos.size == 0:
            return wts
        k = max(1, int(np.ceil(rule.top_fraction * pos.size)))
        out = np.zeros_like(wts)
        keep = np.argpartition(wts.ravel(), wts.size - k)[wts.size - k :]
        out.flat[keep] = wts.flat[keep]
        return out
    on_edge = wts * edges
    return on_edge if on_edge.sum() > 0 else wts


def object_edges(p: Perception, rule: LocateRule) -> np.ndarray:
    """(S, S) bool: crop pixels within ``rule.edge_px`` of the object's silhouette (the
    boundary of the undilated mask, the pixels above the table) or of a crease (the
    surface normal turning by ``rule.crease_deg``)."""
    S = p.mask.shape[-1]
    raw = p.segmentation.raw_mask.astype(np.uint8)
    mask = cv2.warpAffine(raw, p.A_crop, (S, S), flags=cv2.INTER_NEAREST) > 0
    pts = p.points_C
    valid = mask & np.isfinite(pts[..., 2])
    k = max(1, int(rule.edge_px))
    kernel = np.ones((2 * k + 1, 2 * k + 1), np.uint8)
    inner = cv2.erode(valid.astype(np.uint8), kernel, borderValue=0) > 0
    silhouette = valid & ~inner
    # Normals from the points k pixels apart (the crop repeats frame pixels when it
    # enlarges, so neighbours one pixel apart may be one point).
    z = np.where(valid[..., None], pts, np.nan)
    du = np.full_like(z, np.nan)
    dv = np.full_like(z, np.nan)
    du[:, k:-k] = z[:, 2 * k :] - z[:, : -2 * k]
    dv[k:-k] = z[2 * k :] - z[: -2 * k]
    n = np.cross(du, dv)
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / norm
    cos = np.cos(np.deg2rad(rule.crease_deg))
    crease = np.zeros(mask.shape, bool)
    for a, b in ((n[:, : -2 * k], n[:, 2 * k :]), (n[: -2 * k], n[2 * k :])):
        with np.errstate(invalid="ignore"):
            turned = np.nan_to_num(np.sum(a * b, -1), nan=1.0) < cos
        if a.shape[1] != mask.shape[1]:
            crease[:, k:-k] |= turned
        else:
            crease[k:-k] |= turned
    crease = cv2.dilate(crease.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    return (silhouette | crease) & valid


@dataclass
class Footprint:
    """The object seen from above: the smallest rectangle around its points projected on
    the table's plane, in the table-aligned basis (x, y in the plane, up its normal)."""

    basis_C: np.ndarray
    """(3, 3) columns x, y, up (camera frame)."""
    corners: np.ndarray
    """(4, 2) rectangle corners in the plane's (x, y) coordinates (m), in order."""


def footprint(p: Perception) -> Footprint | None:
    """The ``Footprint`` of the object's points (the undilated mask's); None with fewer
    than 3 points."""
    S = p.mask.shape[-1]
    raw = p.segmentation.raw_mask.astype(np.uint8)
    mask = cv2.warpAffine(raw, p.A_crop, (S, S), flags=cv2.INTER_NEAREST) > 0
    pts = p.points_C[mask & np.isfinite(p.points_C[..., 2])]
    if len(pts) < 3:
        return None
    up = np.asarray(p.segmentation.up_C, float)
    up = up / np.linalg.norm(up)
    x = np.array([0.0, 0.0, 1.0]) - up[2] * up
    x /= np.linalg.norm(x)
    basis = np.stack([x, np.cross(up, x), up], axis=1)
    q = (pts @ basis[:, :2]).astype(np.float32)
    corners = cv2.boxPoints(cv2.minAreaRect(q)).astype(np.float64)
    return Footprint(basis, corners)


def snap_to_footprint(p_C: np.ndarray, fp: Footprint, corner: bool) -> np.ndarray:
    """``p_C`` moved in the table's plane to the footprint's nearest corner (``corner``)
    or nearest outline point, its height along the table's normal kept."""
    c = fp.basis_C.T @ p_C
    q = c[:2]
    if corner:
        best = fp.corners[int(np.argmin(np.linalg.norm(fp.corners - q, axis=1)))]
    else:
        a, b = fp.corners, np.roll(fp.corners, -1, axis=0)
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.maximum((ab**2).sum(1), 1e-12), 0, 1)
        near = a + t[:, None] * ab
        best = near[int(np.argmin(np.linalg.norm(near - q, axis=1)))]
    return fp.basis_C @ np.array([best[0], best[1], c[2]])


def _location_grid(
    p: Perception, shape: tuple[int, int], geometry=None, rule: LocateRule | None = None
):
    """Per location-map entry: its 3D point (zeros where invalid), whether it is valid
    (a finite point inside the mask), and the crop pixel column / row it stands for; with
    an 'edge' ``rule``, also whether it lies on an object edge (``object_edges``)."""
    h, w = shape
    if geometry is None:
        cols, rows = np.arange(w, dtype=float), np.arange(h, dtype=float)
    else:
        cols = geometry.offset + geometry.stride * np.arange(w, dtype=float)
        rows = geometry.offset + geometry.stride * np.arange(h, dtype=float)
    S = p.points_C.shape[0]
    ri = np.clip(np.round(rows).astype(int), 0, S - 1)
    ci = np.clip(np.round(cols).astype(int), 0, S - 1)
    pts = p.points_C[ri][:, ci]
    valid = np.isfinite(pts[..., 2]) & (p.mask.numpy()[ri][:, ci] > 0)
    grid = (np.nan_to_num(pts).astype(np.float64), valid, cols, rows)
    if rule is not None and rule.by == "edge":
        grid += (object_edges(p, rule)[ri][:, ci],)
    elif rule is not None and rule.by in ("corner", "outline"):
        grid += (footprint(p),)
    return grid


def reference_trace(
    backbone: Backbone,
    p: Perception,
    feature: tuple[int, ...],
    gate: bool = True,
    rule: LocateRule | None = None,
) -> Located:
    """The plain implementation: a full masked forward pass from the image and a full
    backward pass for every step of the path."""
    i3, i4, i5 = backbone.role_indices

    def forward():
        x = p.x.clone().requires_grad_(True)
        outs = backbone.forward_stages(x, p.mask, upto=i5, keep=(i3, i4, i5))
        for o in outs.values():
            o.retain_grad()
        return x, outs

    x, outs = forward()
    unit, value = _argmax2d(outs[i5][0, feature[0]].detach())
    stage, f = i5, feature[0]
    if value <= 0:
        return Located(0.0, unit, None)
    for level, lower in ((1, i4), (2, i3)):
        if len(feature) <= level:
            break
        outs[stage][0, f, unit[0], unit[1]].backward()
        g = outs[lower].grad[0]
        if gate:
            g = g * (outs[lower][0] > 0)
        f = feature[level]
        unit, value = _argmax2d(g[f].detach())
        stage = lower
        x, outs = forward()
        if value <= 0:
            return Located(0.0, unit, None)
    outs[stage][0, f, unit[0], unit[1]].backward()
    s = x.grad[0].abs().sum(0).numpy()
    return locate_from_saliency(s, p, value, unit, rule=rule)
