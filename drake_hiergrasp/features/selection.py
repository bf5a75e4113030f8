"""Which object, and which grasp type: choosing by conv-5 responses.

Given a frame with several objects on the table and one or more grasp models (one per grasp
type), each object region is perceived on its own (its own crop, so scale is normalised as
in training) and each model's consistent conv-5 filters score it (``conv5_score``). The
object and grasp type with the highest score win: the features decide, as in the paper's
clutter experiments, but per object, so a small target in a wide view is seen at the scale
the features were learned at.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from drake_hiergrasp.errors import LearningError, NoGraspError
from drake_hiergrasp.features import parallel
from drake_hiergrasp.features.contact import DEFAULT_CONTACT, ContactConfig, touch_surface
from drake_hiergrasp.features.model import GraspModel, GraspPrediction
from drake_hiergrasp.features.prediction import conv5_score, predict
from drake_hiergrasp.features.tracing import Tracer, perceive_and_trace
from drake_hiergrasp.geometry import mask_bounds
from drake_hiergrasp.perception.backbones import Backbone
from drake_hiergrasp.perception.masked_cnn import working_frame
from drake_hiergrasp.perception.segmentation import Segmentation, Target, segment_object
from drake_hiergrasp.sensing.frame import RgbdFrame


@dataclass
class ObjectChoice:
    """The chosen object and grasp type, with every score that was compared."""

    object_index: int
    """Index into ``Segmentation.objects``."""
    object_type: str
    scores: list[dict[str, float]]
    """Per object region (``Segmentation.objects`` order): conv-5 score by grasp type."""
    boxes: list[tuple[int, int, int, int]] = field(default_factory=list)
    """Per object region: its (u0, v0, u1, v1) pixel box."""
    tracer: Tracer | None = None
    """The chosen object's perceived frame, ready for ``predict(..., tracer=...)``."""


def _box(mask: np.ndarray) -> tuple[int, int, int, int]:
    """(u0, v0, u1, v1), half-open: the mask's box in pixels."""
    r0, r1, c0, c1 = mask_bounds(mask)
    return c0, r0, c1, r1


def choose_object(
    models: Sequence[GraspModel],
    backbone: Backbone,
    frame: RgbdFrame,
    segmentation: Segmentation,
    max_objects: int = 8,
) -> ObjectChoice:
    """Scores every object region (the ``max_objects`` largest) with every model and picks
    the best (object, type). Models must share one backbone and perception config."""
    if not models:
        raise LearningError("give at least one model")
    types = [m.object_type for m in models]
    if len(set(types)) != len(types):
        raise LearningError(f"give one model per grasp type, got types {types}")
    config, locate_at = models[0].perception, models[0].config.locate_at
    for m in models[1:]:
        if (m.backbone, tuple(m.roles)) != (models[0].backbone, tuple(models[0].roles)):
            raise LearningError(
                f"the models use different backbones ({models[0].backbone} and {m.backbone}); "
                "choose between models of one backbone"
            )
    if not segmentation.objects:
        raise LearningError("no object regions to choose from")
    scores = []
    h, w = frame.depth.shape
    n = min(max_objects, len(segmentation.objects))
    boxes = [_box(segmentation.objects[k]) for k in range(n)]
    # Objects wholly in view are preferred to ones cut by the image's border (seen in
    # part, often the robot's own grippers) unless a cut one scores far higher
    # (``CUT_MARGIN``); a cut object is chosen when it is all there is.
    cut = [n > 1 and _cut(boxes[k], w, h) for k in range(n)]
    tracers = []
    with parallel.one_torch_thread():
        for k in range(n):
            seg = segmentation.with_object(k)
            tracer = perceive_and_trace(
                frame, backbone, config, locate_at, seg, rule=models[0].config.locate_rule()
            )
            scores.append({m.object_type: conv5_score(m, backbone, tracer.p) for m in models})
            tracers.append(tracer)
    k = pick_region([max(s.values()) for s in scores], cut)
    t = max(scores[k], key=scores[k].get)
    return ObjectChoice(k, t, scores, boxes, tracers[k])


def pick_region(scores: Sequence[float], cut: Sequence[bool]) -> int:
    """The index of the region ``choose_object`` takes: the best-scoring whole one, unless
    one cut by the image's border (``cut``) scores over ``CUT_MARGIN`` times as much (or
    no region is whole)."""
    whole = [k for k in range(len(scores)) if not cut[k]]
    parts = [k for k in range(len(scores)) if cut[k]]
    best = max(whole, key=lambda k: scores[k], default=None)
    best_cut = max(parts, key=lambda k: scores[k], default=None)
    if best is None or (best_cut is not None and scores[best_cut] > CUT_MARGIN * scores[best]):
        return best_cut
    return best


CUT_MARGIN = 2.0
"""``choose_object`` takes an object cut by the image's border over the whole ones only when
its score is this many times theirs. Measured (development sets only): the robot's grippers
cut by the border of the real frames of ``shared/real_rgbd`` (primesense_single and
primesense_clutter, 15 frames, SqueezeNet models of the realistic renders) scored at most
1.47 times the best whole object; on the paper-like development renders' clutter scenes
(seeds 31-33) three targets standing across the image's lower edge scored 3.1-4.1 times
the best whole distractor; a cut object was never chosen then, and those were 3 of the 6
failed cases of 72 with the object chosen first."""


def _cut(box: tuple[int, int, int, int], w: int, h: int) -> bool:
    u0, v0, u1, v1 = box
    return u0 == 0 or v0 == 0 or u1 == w or v1 == h


@dataclass
class SceneGrasp:
    """The outcome of ``grasp_in_scene``: the chosen object and type, and either a grasp
    prediction or the reason there is none."""

    choice: ObjectChoice
    segmentation: Segmentation
    prediction: GraspPrediction | None = None
    reason: str | None = None
    """Why there is no grasp (None when there is one)."""
    model: GraspModel | None = None
    """The model that made the prediction (of ``choice.object_type``)."""
    frame: RgbdFrame | None = None
    """The frame as perceived (``working_frame``: pixels, masks and boxes refer to it)."""
    scale: float = 1.0
    """Its pixels per pixel of the frame given."""
    shift: float = 0.0
    """How far ``contact`` slid the grasp along its thumb-index line (m)."""

    @property
    def object_mask(self) -> np.ndarray:
        """(H, W) bool raw mask of the chosen object."""
        return self.segmentation.objects[self.choice.object_index]


def grasp_in_scene(
    models: Sequence[GraspModel],
    backbone: Backbone,
    frame: RgbdFrame,
    target: Target | None = None,
    max_objects: int = 8,
    contact: ContactConfig | None = DEFAULT_CONTACT,
) -> SceneGrasp:
    """Grasp points for one object of a real or rendered scene (perceived at the models'
    working resolution, ``working_frame``).

    With a ``target`` (pixel, box or mask) that object is grasped; without one, every
    object region on the table is scored and the features choose (``choose_object``).
    With several models (one per grasp type) the type whose conv-5 features respond most
    on the object is used. Frame problems (no table, nothing at the target) raise
    ``FrameError``; a prediction that finds no grasp is returned with its reason. With a
    ``contact`` configuration (off by default, ``features.contact.DEFAULT_CONTACT``) the
    grasp is then slid along its thumb-index line onto the object's observed surface
    (``features.contact.touch_surface``; ``SceneGrasp.shift`` says how far)."""
    frame, s = working_frame(frame, models[0].perception.working_width)
    if target is not None:
        target = target.scaled(s, frame.depth.shape)
    config = models[0].perception.segmentation
    seg = segment_object(frame, config, target)
    choice = choose_object(models, backbone, frame, seg, max_objects)
    model = next(m for m in models if m.object_type == choice.object_type)
    try:
        prediction = predict(model, backbone, tracer=choice.tracer)
    except NoGraspError as e:
        return SceneGrasp(choice, seg, None, str(e), model, frame, s)
    shift = 0.0
    if contact is not None:
        obj = seg.objects[choice.object_index]
        c = touch_surface(prediction.points_C, frame.depth, frame.K, obj, seg.plane_C, contact)
        prediction = dataclasses.replace(prediction, points_C=c.points_C)
        shift = c.shift
    return SceneGrasp(choice, seg, prediction, None, model, frame, s, shift)
