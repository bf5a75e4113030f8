"""Receptive-field-windowed back-propagation to the image through SqueezeNet (exact).

The gradient of one unit with respect to a lower layer is zero outside the unit's receptive
field, and, in a masked forward pass, outside the object mask of every stage. ``WindowedBackprop``
keeps the forward pass's intermediate maps (squeeze outputs, stage outputs, max-pooling
indices) and back-propagates by hand through only the window of each map that can carry a
non-zero gradient: the unit's receptive field there, cut to the map and to the bounding box of
the stage's mask. Every step is the transpose of the forward one (ReLU gates read from the
stored outputs, the mask folded into the stage output's gate, max pooling routed through the
forward pass's indices), so the gradient map equals autograd's on the full crop up to float
rounding (``tests/test_features.py`` checks it against ``torch.autograd``).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from drake_hiergrasp.perception.backbones import Backbone, Fire, _PoolThen

Box = tuple[int, int, int, int]
"""(r0, r1, c0, c1), half-open, in a map's units."""


def _cut(box: Box, other: Box) -> Box:
    return (
        max(box[0], other[0]),
        min(box[1], other[1]),
        max(box[2], other[2]),
        min(box[3], other[3]),
    )


def _empty(box: Box) -> bool:
    return box[1] <= box[0] or box[3] <= box[2]


def _bbox(m: torch.Tensor) -> Box:
    """Bounding box of the non-zero entries of a 2-D map ((0, 0, 0, 0) if none)."""
    rows = torch.nonzero(m.any(1)).flatten()
    cols = torch.nonzero(m.any(0)).flatten()
    if rows.numel() == 0:
        return (0, 0, 0, 0)
    return (int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1)


@dataclass
class _Stage:
    kind: str  # 'conv' (conv1 + ReLU) or 'fire' (optionally after a 3x3/2 max pool)
    gate: torch.Tensor  # (1, C, h, w) 1.0 where the masked stage output is > 0, else 0.0
    box: Box  # bounding box of the stage's mask (gradients outside it are zero)
    s_gate: torch.Tensor | None = None  # (1, S, h, w) squeeze output > 0 (fire)
    w_sq: torch.Tensor | None = None  # (Cin, S) squeeze weights, transposed
    w_e1: torch.Tensor | None = None  # (S, E) expand 1x1 weights, transposed
    w_e3: torch.Tensor | None = None  # (S 3 3, E) expand 3x3 weights as columns
    pool_rows: torch.Tensor | None = None  # (Cin, hp, wp) input row of each pooled max
    pool_cols: torch.Tensor | None = None  # ... and its column
    pool_in: tuple[int, int] | None = None  # the pool's input size
    w_cols: torch.Tensor | None = None  # conv1 weights as (Cin k k, Cout)
    kernel: int = 1
    stride: int = 1


def _weights(backbone: Backbone) -> list[dict]:
    """Per stage, its weights laid out for the backward steps (computed once per backbone:
    its parameters are frozen)."""
    cached = _WEIGHTS.get(backbone)
    if cached is not None:
        return cached
    out = []
    for k, st in enumerate(backbone.stages):
        if k == 0:
            conv = st[0]
            out.append({"w_cols": conv.weight.reshape(conv.weight.shape[0], -1).t().contiguous()})
            continue
        fire = st.module if isinstance(st, _PoolThen) else st
        w3 = fire.expand3x3.weight  # (E, S, 3, 3)
        E, S = w3.shape[:2]
        out.append(
            {
                "w_sq": fire.squeeze.weight[:, :, 0, 0].t().contiguous(),
                "w_e1": fire.expand1x1.weight[:, :, 0, 0].t().contiguous(),
                # The transposed 3x3 expand as columns: row (s, dy, dx) of a 3x3 patch.
                "w_e3": w3.permute(1, 2, 3, 0).reshape(S * 9, E).contiguous(),
            }
        )
    _WEIGHTS[backbone] = out
    return out


_WEIGHTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def supports(backbone: Backbone) -> bool:
    """Whether the backbone is built from the stages this module can back-propagate:
    an unpadded conv + ReLU first, then fire modules, some after a 3x3/2 max pool."""
    for i, st in enumerate(backbone.stages):
        if isinstance(st, Fire) or (isinstance(st, _PoolThen) and isinstance(st.module, Fire)):
            continue
        if i == 0 and isinstance(st, torch.nn.Sequential) and len(st) == 2:
            conv, relu = st
            if (
                isinstance(conv, torch.nn.Conv2d)
                and isinstance(relu, torch.nn.ReLU)
                and conv.padding == (0, 0)
                and conv.dilation == (1, 1)
                and conv.groups == 1
                and conv.kernel_size[0] == conv.kernel_size[1]
                and conv.stride[0] == conv.stride[1]
            ):
                continue
        return False
    return True


class WindowedBackprop:
    """Exact windowed gradients of single units of one masked forward pass (see module).

    Gradients carry a leading batch dimension: B seeds on the same window go back together.
    With ``start`` > 0, ``x`` is the (masked) output of stage ``start`` - 1 and only the
    stages from ``start`` on are kept: gradients then go down to stage ``start`` - 1 at
    the lowest (layer-to-layer gradients need no more). The outputs of the stages in
    ``keep`` are kept in ``activations`` (as ``Backbone.forward_stages`` gives them).
    """

    def __init__(
        self,
        backbone: Backbone,
        x: torch.Tensor,
        mask: torch.Tensor,
        upto: int,
        start: int = 0,
        keep: tuple[int, ...] = (),
    ):
        if not supports(backbone):
            raise ValueError(f"windowed back-propagation does not support {backbone.name}")
        self.shape = tuple(x.shape[-2:])
        self.start = start
        self.stages: list[_Stage | None] = [None] * start
        self.shapes: list[tuple[int, int, int]] = [None] * (start - 1) + (
            [tuple(x.shape[1:])] if start > 0 else []
        )
        """(C, h, w) of each stage's output."""
        self.activations: dict[int, torch.Tensor] = {}
        weights = _weights(backbone)
        # The same operations as ``Backbone.forward_stages`` (so the same activations, bit
        # for bit), the ReLUs and masks applied in place.
        with torch.no_grad():
            h = x
            for k in range(start, upto + 1):
                st = backbone.stages[k]
                if k == 0:
                    conv = st[0]
                    h = F.relu(conv(h), inplace=True)
                    h.mul_(backbone.stage_mask(mask, k, h.shape[-2:]))
                    info = _Stage(
                        "conv",
                        (h > 0).float(),
                        _bbox(h[0].amax(0) > 0),
                        w_cols=weights[0]["w_cols"],
                        kernel=conv.kernel_size[0],
                        stride=conv.stride[0],
                    )
                else:
                    fire = st.module if isinstance(st, _PoolThen) else st
                    rows = cols = pool_in = None
                    if isinstance(st, _PoolThen):
                        pool_in = tuple(h.shape[-2:])
                        h, idx = F.max_pool2d(h, 3, 2, ceil_mode=True, return_indices=True)
                        rows, cols = idx[0] // pool_in[1], idx[0] % pool_in[1]
                    s = F.relu(fire.squeeze(h), inplace=True)
                    h = torch.cat(
                        [
                            F.relu(fire.expand1x1(s), inplace=True),
                            F.relu(fire.expand3x3(s), inplace=True),
                        ],
                        1,
                    )
                    h.mul_(backbone.stage_mask(mask, k, h.shape[-2:]))
                    info = _Stage(
                        "fire",
                        (h > 0).float(),
                        _bbox(h[0].amax(0) > 0),
                        s_gate=(s > 0).float(),
                        w_sq=weights[k]["w_sq"],
                        w_e1=weights[k]["w_e1"],
                        w_e3=weights[k]["w_e3"],
                        pool_rows=rows,
                        pool_cols=cols,
                        pool_in=pool_in,
                    )
                self.stages.append(info)
                self.shapes.append(tuple(h.shape[1:]))
                if k in keep:
                    self.activations[k] = h

    # ---------------------------------------------------------------------------------------
    def unit_grads(self, stage: int, filters, unit: tuple[int, int], to: int = -1):
        """d out_stage[f, unit] / d (image, or stage ``to``'s output) for each f in
        ``filters`` (all at the same unit): (gradients (B, C, h, w) on a window, its box)."""
        g = torch.zeros(len(filters), self.shapes[stage][0], 1, 1)
        g[torch.arange(len(filters)), torch.as_tensor(list(filters))] = 1.0
        return self.backward(stage, g, (unit[0], unit[0] + 1, unit[1], unit[1] + 1), to)

    def backward(self, stage: int, g: torch.Tensor, box: Box, to: int = -1):
        """Back-propagates ``g`` (B, C, h, w), gradients on ``box`` of stage ``stage``'s
        output, down to the image (``to`` = -1) or to the output of stage ``to`` (before
        that stage's gate, as autograd gives it for a leaf there). Returns the gradient
        windows and their box (pixels, or units of stage ``to``); outside it the gradient
        is zero."""
        if to < self.start - 1:
            raise ValueError(f"this forward pass was kept from stage {self.start} only")
        for k in range(stage, to, -1):
            st = self.stages[k]
            cut = _cut(box, st.box)
            if _empty(cut):
                c = 3 if to < 0 else self.shapes[to][0]
                return torch.zeros(g.shape[0], c, 0, 0), (0, 0, 0, 0)
            g = g[..., cut[0] - box[0] : cut[1] - box[0], cut[2] - box[2] : cut[3] - box[2]]
            box = cut
            # (A broadcast product with a strided slice of the gate is several times slower
            # than with a contiguous copy of it.)
            g = g * st.gate[..., box[0] : box[1], box[2] : box[3]].contiguous()
            if st.kind == "conv":
                g, box = self._conv_backward(st, g, box)
            else:
                g, box = self._fire_backward(st, g, box)
        return g, box

    @staticmethod
    def _conv_backward(st: _Stage, g: torch.Tensor, box: Box):
        """Transpose of the unpadded strided convolution: columns, then fold (col2im)."""
        r0, r1, c0, c1 = box
        B, C = g.shape[:2]
        k, s = st.kernel, st.stride
        cols = torch.matmul(st.w_cols, g.reshape(B, C, -1))
        out = ((r1 - r0 - 1) * s + k, (c1 - c0 - 1) * s + k)
        img = F.fold(cols, out, k, stride=s)
        return img, (s * r0, s * r0 + out[0], s * c0, s * c0 + out[1])

    @staticmethod
    def _fire_backward(st: _Stage, g: torch.Tensor, box: Box):
        """Transpose of a fire module on a window: both expand convolutions at once as
        columns folded back onto the squeeze map (the 3x3 one, padded by 1, grows the
        window by one unit on each side), the squeeze ReLU's gate, the squeeze 1x1, and
        the max pool (if any) routed through its indices. Matrix products and folds have
        no per-shape compilation, so windows of any size cost only their arithmetic."""
        B = g.shape[0]
        _, S, H, W = st.s_gate.shape
        r0, r1, c0, c1 = box
        h, w = r1 - r0, c1 - c0
        E = st.w_e1.shape[1]
        g = g.reshape(B, 2 * E, h * w)
        cols = torch.matmul(st.w_e3, g[:, E:])
        gs = F.fold(cols, (h + 2, w + 2), 3)  # rows r0-1 .. r1, cols c0-1 .. c1 (inclusive)
        e1 = torch.matmul(st.w_e1, g[:, :E]).reshape(B, S, h, w)
        gs[..., 1 : h + 1, 1 : w + 1] += e1
        sb = (max(r0 - 1, 0), min(r1 + 1, H), max(c0 - 1, 0), min(c1 + 1, W))
        gs = gs[..., sb[0] - r0 + 1 : sb[1] - r0 + 1, sb[2] - c0 + 1 : sb[3] - c0 + 1]
        gs = gs * st.s_gate[..., sb[0] : sb[1], sb[2] : sb[3]].contiguous()
        hs, ws = sb[1] - sb[0], sb[3] - sb[2]
        gx = torch.matmul(st.w_sq, gs.reshape(B, S, hs * ws))
        cin = gx.shape[1]
        if st.pool_in is None:
            return gx.reshape(B, cin, hs, ws), sb
        # Max pooling 3x3/2: each pooled value came from the input unit its index names.
        Hi, Wi = st.pool_in
        pb = (2 * sb[0], min(2 * sb[1] + 1, Hi), 2 * sb[2], min(2 * sb[3] + 1, Wi))
        hp, wp = pb[1] - pb[0], pb[3] - pb[2]
        rows = st.pool_rows[:, sb[0] : sb[1], sb[2] : sb[3]] - pb[0]
        cols_ = st.pool_cols[:, sb[0] : sb[1], sb[2] : sb[3]] - pb[2]
        local = (rows * wp + cols_).reshape(1, cin, -1).expand(B, cin, hs * ws)
        gp = torch.zeros(B, cin, hp * wp)
        gp.scatter_add_(2, local, gx)
        return gp.reshape(B, cin, hp, wp), pb
