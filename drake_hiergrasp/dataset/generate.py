"""Generating the R2 grasping dataset (paper Section V) in Drake.

For each training object: ``records_per_object`` scenes with the object at a random pose in
the working area (position, yaw; cuboids also turned around or laid on another face) under
random lighting (direction, intensity, colour), each rendered by R2's head camera and
given a demonstrated grasp solved by IK (``demonstration.py``). Then cluttered scenes (one
target cylinder or cuboid among 3-6 distractors, some touching it or standing in front of
it) and scenes of the novel objects. Everything is drawn from one seed: the same seed gives
identical arrays.

To make the renders look like real frames (``dataset.realism``), by default each scene
also gets a camera drawn at another distance, tilt and focal length (``camera``), a table
texture and background colour, exposure jitter on the colour image (``appearance``), a
depth sensor's faults on the depth image (``depth_noise``), and objects whose faces carry
varied art (``object_textures``). Each is switchable on its own, for ablations; with all of
them off the generator draws exactly the scenes it drew before they existed.
"""

from __future__ import annotations

import dataclasses
import gc
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import LightParameter, Rgba
from tqdm import tqdm

from drake_hiergrasp.dataset.demonstration import (
    DemonstrationSolver,
    GraspRule,
    grasp_targets,
)
from drake_hiergrasp.dataset.realism import (
    AppearanceRanges,
    CameraRanges,
    apply_exposure,
    hide_from_cameras,
    sample_background,
    sample_camera,
    sample_room,
)
from drake_hiergrasp.dataset.store import DatasetWriter, GraspRecord
from drake_hiergrasp.errors import FrameError
from drake_hiergrasp.jobs import Job, run_jobs
from drake_hiergrasp.paths import cache_dir
from drake_hiergrasp.robot.r2 import HAND_FRAME, INDEX_TIP, THUMB_TIP
from drake_hiergrasp.scene.build import (
    boxes_overlap,
    build_scene,
    camera_pose_in_world,
    object_pose_on_table,
    table_top_height,
)
from drake_hiergrasp.scene.objects import SceneError, load_object_set
from drake_hiergrasp.scene.scenario import PlacedObject, Scenario, load_scenario
from drake_hiergrasp.scene.textures import STYLES
from drake_hiergrasp.sensing.depth_noise import DepthNoiseConfig, apply_depth_noise
from drake_hiergrasp.sensing.frame import RgbdFrame
from drake_hiergrasp.sensing.rgbd import add_rgbd_sensor, read_frame

SPLITS = ("single", "clutter", "novel")
MIN_OBJECT_PIXELS = 400


@dataclass
class LightingRanges:
    """Ranges the lights of each scene are drawn from."""

    key_intensity: list[float] = field(default_factory=lambda: [0.45, 1.0])
    """Key light (from the camera's side), intensity range."""
    key_off_axis: float = 0.5
    """Key light direction: (dx, dy, 1) in the camera frame, |dx|, |dy| up to this."""
    fill_intensity: list[float] = field(default_factory=lambda: [0.15, 0.7])
    """Fill light from above (world frame, random azimuth), intensity range."""
    warmth: list[float] = field(default_factory=lambda: [-1.0, 1.0])
    """Colour temperature: -1 cool (bluish) .. +1 warm (orange)."""


@dataclass
class DatasetConfig:
    """What to generate. Defaults are the paper's dataset: 12 x 10 + 24 clutter."""

    seed: int = 2017
    records_per_object: int = 10
    clutter_per_type: int = 12
    novel_per_object: int = 5
    objects: list[str] = field(default_factory=list)
    """Training objects to use (empty: all of ``training``)."""
    novel_objects: list[str] = field(default_factory=list)
    """Novel objects to use (empty: all of ``novel_set``)."""
    novel_set: str = "novel"
    """The object set of the ``novel`` split (a name in ``models/objects/`` or a path):
    ``generated_test`` for the generated test objects (``scene.generated``)."""
    distractors: list[int] = field(default_factory=lambda: [3, 6])
    """Number of distractors per clutter scene, inclusive range."""
    yaw_range_deg: list[float] = field(default_factory=lambda: [-35.0, 35.0])
    turn_around_probability: float = 0.3
    """Cuboids: chance of showing their back face to the camera (yaw + 180 deg)."""
    cuboid_uprights: list[str] = field(default_factory=lambda: ["+z", "-z"])
    """Faces a cuboid may rest on: standing, or upside down (its label and lid change
    places). "+y"/"-y" (lying on a side) are possible too; they change the silhouette so
    much that the cuboids' cross-validation error grows, so they are not in the
    paper-like default."""
    max_cuboid_height: float = 0.16
    """A cuboid is not laid on a face that makes it taller than this (m)."""
    lighting: LightingRanges = field(default_factory=LightingRanges)
    rule: GraspRule = field(default_factory=GraspRule)
    max_pose_tries: int = 25
    """Poses drawn per record before giving up (unreachable, invisible or colliding)."""
    camera: CameraRanges = field(default_factory=CameraRanges)
    """Per-scene camera pose and intrinsics (``camera.enabled = False``: R2's head camera)."""
    appearance: AppearanceRanges = field(default_factory=AppearanceRanges)
    """Per-scene table texture, background colour and colour exposure (each switchable)."""
    depth_noise: DepthNoiseConfig = field(default_factory=DepthNoiseConfig)
    """Sensor faults applied to the rendered depth (``depth_noise.enabled = False``: the
    exact rendered depth). The record stores the faulty depth."""
    perceivable_fraction: float = 0.5
    """A record is kept only when the project's table removal (``perception.segmentation``
    with its default config, as learning uses it) puts at least this fraction of the
    target's pixels in its object mask; else the scene is drawn again. It catches the
    drawn views whose dominant plane is the floor or a wall, or whose depth faults hide the
    target. 0: no check."""
    object_textures: str = "varied"
    """Texture style of the targets and distractors, overriding the object sets' own
    (``TextureSpec.style``, "labels" unless a set says otherwise): "varied" (photographs and
    mixed label kinds, no shared lid), "labels" (the original procedural labels, every lid
    the same disc) or "" (each object set's own style)."""


def small_config(seed: int = 2017) -> DatasetConfig:
    """A small dataset for tests and the demo: 2 objects per type x 3 records, 2 clutter
    scenes per type, 1 scene per novel object of 2."""
    return DatasetConfig(
        seed=seed,
        records_per_object=3,
        clutter_per_type=2,
        novel_per_object=1,
        objects=["maxwell_can", "blue_jar", "redtea_box", "tazo_box"],
        novel_objects=["tumbler", "cracker_box"],
    )


def demo_config(seed: int = 2017) -> DatasetConfig:
    """The demo's dataset (``hiergrasp demo``): every training object (6 per type) x 5
    records, 2 clutter scenes per type, 1 scene per novel object of 2. The novel scenes,
    where the demo's trials place their objects, are ``small_config``'s."""
    return DatasetConfig(
        seed=seed,
        records_per_object=5,
        clutter_per_type=2,
        novel_per_object=1,
        objects=[],
        novel_objects=["tumbler", "cracker_box"],
    )


def without_realism(config: DatasetConfig) -> DatasetConfig:
    """``config`` with every realism change off (head camera, wood table, no room, renderer
    background, exact colour and depth, the original labels): the dataset as generated
    before those changes, record for record."""
    return dataclasses.replace(
        config,
        camera=dataclasses.replace(config.camera, enabled=False),
        appearance=dataclasses.replace(
            config.appearance, table_textures=[], background=False, room=False, exposure=False
        ),
        depth_noise=dataclasses.replace(config.depth_noise, enabled=False),
        object_textures="labels",
    )


def sample_lights(rng: np.random.Generator, ranges: LightingRanges) -> list[LightParameter]:
    """A key light from the camera's side and a fill light from above, randomised."""
    w = rng.uniform(*ranges.warmth)
    tint = Rgba(min(1.0, 1 + 0.15 * w), 1 - 0.05 * abs(w), min(1.0, 1 - 0.25 * w))
    dx, dy = rng.uniform(-ranges.key_off_axis, ranges.key_off_axis, 2)
    az = rng.uniform(0, 2 * np.pi)
    return [
        LightParameter(
            type="directional",
            color=tint,
            frame="camera",
            intensity=float(rng.uniform(*ranges.key_intensity)),
            direction=[float(dx), float(dy), 1.0],
        ),
        LightParameter(
            type="directional",
            color=Rgba(1, 1, 1),
            frame="world",
            intensity=float(rng.uniform(*ranges.fill_intensity)),
            direction=[float(np.cos(az)), float(np.sin(az)), -2.0],
        ),
    ]


def lights_as_dicts(lights: list[LightParameter]) -> list[dict]:
    return [
        {
            "type": lt.type,
            "frame": lt.frame,
            "intensity": lt.intensity,
            "direction": np.asarray(lt.direction).tolist(),
            "color": [lt.color.r(), lt.color.g(), lt.color.b()],
        }
        for lt in lights
    ]


@dataclass
class _Job:
    split: str
    target: str
    index: int
    seed: list[int]


def plan_jobs(config: DatasetConfig) -> list[_Job]:
    """The records to generate, in order, each with its own seed."""
    training = load_object_set("training")
    names = config.objects or list(training)
    for n in names:
        if n not in training:
            raise SceneError(f"dataset objects: '{n}' is not a training object")
    novel_names = config.novel_objects or list(load_object_set(config.novel_set))
    jobs = []
    for i, name in enumerate(names):
        for k in range(config.records_per_object):
            jobs.append(_Job("single", name, k, [config.seed, 0, i, k]))
    for t, grasp_type in enumerate(("cylinder", "cuboid")):
        typed = [n for n in names if training[n].grasp_type == grasp_type]
        for k in range(config.clutter_per_type if typed else 0):
            jobs.append(_Job("clutter", typed[k % len(typed)], k, [config.seed, 1, t, k]))
    for i, name in enumerate(novel_names):
        for k in range(config.novel_per_object):
            jobs.append(_Job("novel", name, k, [config.seed, 2, i, k]))
    return jobs


class DatasetGenerator:
    """Turns jobs into records (render, demonstrate, measure)."""

    def __init__(self, config: DatasetConfig, base: Scenario | None = None):
        self.config = config
        self.base = base or load_scenario("default")
        self.training = load_object_set("training")
        self.novel = load_object_set(config.novel_set)
        self.distractors = load_object_set("distractors")
        self.X_WC = camera_pose_in_world(self.base.r2)
        """The head camera's optical frame (the parent frame of drawn cameras)."""
        self.table_top_z = table_top_height(self.base)
        if config.object_textures not in (*STYLES, ""):
            raise SceneError(
                f"dataset object_textures '{config.object_textures}' must be one of "
                f"{STYLES} or empty"
            )
        self.warm: dict = {}
        """IK warm starts (the last solution per grasp type) within one record's pose tries;
        cleared for each record (``make_record``)."""
        self.first_try = []  # per IK problem: solved on its first attempt?

    # -- poses -------------------------------------------------------------------------
    def _resting_pose(self, rng, spec) -> PlacedObject:
        cfg = self.config
        x0, x1, y0, y1 = self.base.table.working_area
        yaw = float(rng.uniform(*cfg.yaw_range_deg))
        upright = "+z"
        if spec.grasp_type == "cuboid":
            if rng.uniform() < cfg.turn_around_probability:
                yaw += 180.0
            allowed = [u for u in cfg.cuboid_uprights if _height(spec, u) <= cfg.max_cuboid_height]
            upright = str(rng.choice(allowed or ["+z"]))
        return PlacedObject(
            name=spec.name,
            xy=[float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))],
            yaw_deg=yaw,
            upright=upright,
        )

    def _clutter(self, rng, target: PlacedObject, target_spec, X_WC) -> list[PlacedObject]:
        """3-6 distractors around the target: one may touch it, one may stand in front of
        it (between it and the camera at X_WC); none blocks the side the hand grasps from."""
        lo, hi = self.config.distractors
        n = int(rng.integers(lo, hi + 1))
        names = list(self.distractors)
        X_WT = object_pose_on_table(target_spec, target, 0.0)
        footprints = [(target_spec, X_WT)]
        r_t = float(np.max(target_spec.half_extents()[:2]))
        # Directions (angles in the table plane) as seen from the camera.
        right = X_WC.rotation().matrix()[:2, 0]
        hand_side = np.arctan2(*(right if target_spec.grasp_type == "cylinder" else -right)[::-1])
        toward_camera = np.arctan2(*(X_WC.translation()[:2] - target.xy)[::-1])
        table = self.base.table
        lo_xy = np.array(table.center_xy) - np.array(table.size[:2]) / 2 + 0.05
        hi_xy = np.array(table.center_xy) + np.array(table.size[:2]) / 2 - 0.05
        placed = []
        for k in range(n):
            spec = self.distractors[str(rng.choice(names))]
            r_d = float(np.max(spec.half_extents()[:2]))
            for _ in range(30):
                mode = rng.uniform()
                if k == 0 and mode < 0.5:  # touching the target
                    gap, angle = rng.uniform(0.0, 0.004), rng.uniform(0, 2 * np.pi)
                elif k == 1 and mode < 0.6:  # in front of it, partly occluding
                    gap = rng.uniform(0.005, 0.04)
                    angle = toward_camera + rng.uniform(-0.5, 0.5)
                else:
                    gap, angle = rng.uniform(0.01, 0.12), rng.uniform(0, 2 * np.pi)
                off = (angle - hand_side + np.pi) % (2 * np.pi) - np.pi
                if abs(off) < np.radians(60) and gap < 0.15:
                    continue  # keep the hand's side free
                d = r_t + r_d + gap
                xy = np.array(target.xy) + d * np.array([np.cos(angle), np.sin(angle)])
                if (xy < lo_xy).any() or (xy > hi_xy).any():
                    continue
                cand = PlacedObject(
                    name=spec.name,
                    xy=[float(v) for v in xy],
                    yaw_deg=float(rng.uniform(0, 360)),
                    instance_name=f"{spec.name}_{k}",
                )
                X = object_pose_on_table(spec, cand, 0.0)
                if any(boxes_overlap(spec, X, s2, X2, 1e-4) for s2, X2 in footprints):
                    continue
                footprints.append((spec, X))
                placed.append(cand)
                break
        return placed

    # -- one record ----------------------------------------------------------------------
    def make_record(self, job: _Job) -> GraspRecord:
        """Draws poses until the object is visible and a demonstration exists.

        Each record starts from a cold IK start (no warm start from the records made before
        it), so a record depends only on its job, not on the process that made it or the
        records it made before: a build in this process, on local workers and on Ray gives
        the same records, to the bit. (Warm starts across records made the IK first-try
        rate no higher: 61 % against 64 % cold on the paper-like dataset, session 15, and
        changed 43 of 194 demonstrations and 4 scenes.)"""
        self.warm.clear()
        rng = np.random.default_rng(job.seed)
        specs = self.novel if job.split == "novel" else self.training
        spec = specs[job.target]
        last_error = "no pose tried"
        cfg = self.config
        variants = max(1, cfg.appearance.table_texture_variants)
        for attempt in range(cfg.max_pose_tries):
            # Each realism part draws from its own generator, so that turning one off (an
            # ablation) leaves the others' draws, and the poses and lights, as they were.
            target = self._resting_pose(rng, spec)
            camera, X_WC = self.base.camera, self.X_WC
            if cfg.camera.enabled:
                aim = object_pose_on_table(spec, target, self.table_top_z).translation()
                camera, X_WC = sample_camera(
                    _part_rng(job, attempt, 3), cfg.camera, camera, self.X_WC, aim
                )
            others = self._clutter(rng, target, spec, X_WC) if job.split == "clutter" else []
            lights = sample_lights(rng, cfg.lighting)
            table = self.base.table
            if cfg.appearance.table_textures:
                kinds, r = cfg.appearance.table_textures, _part_rng(job, attempt, 4)
                table = dataclasses.replace(
                    table,
                    texture=str(kinds[int(r.integers(len(kinds)))]),
                    texture_seed=int(r.integers(variants)),
                )
            background = (
                sample_background(_part_rng(job, attempt, 5)) if cfg.appearance.background else []
            )
            room = self.base.room
            if cfg.appearance.room:
                room = sample_room(_part_rng(job, attempt, 6), cfg.appearance, variants)
            scenario = dataclasses.replace(
                self.base,
                object_set="",
                objects=[target] + others,
                lights=lights,
                camera=camera,
                table=table,
                background=background or self.base.background,
                room=room,
                seed=int(np.random.SeedSequence(job.seed).generate_state(1)[0]),
            )
            try:
                record = self._try_scene(job, scenario, spec, specs, rng, attempt)
            except SceneError as e:
                last_error = str(e)
                continue
            if record is not None:
                return record
            last_error = (
                "object not wholly visible, not found by the table removal, or no "
                "demonstration found"
            )
        raise RuntimeError(
            f"{job.split} record {job.index} of '{job.target}': no usable "
            f"scene in {self.config.max_pose_tries} tries ({last_error})"
        )

    def _try_scene(self, job, scenario, spec, specs, rng, attempt) -> GraspRecord | None:
        cfg = self.config
        object_sets = _with_object_sets(
            scenario, specs, self.distractors, texture_style=cfg.object_textures
        )
        scene = build_scene(object_sets, weld_objects=True)
        if cfg.camera.enabled and cfg.camera.hide_robot:
            hide_from_cameras(scene, scene.r2.model)
        sensor = add_rgbd_sensor(scene.builder, scene)
        diagram = scene.builder.Build()
        context = diagram.CreateDefaultContext()
        frame = read_frame(sensor, sensor.GetMyContextFromRoot(context), scenario.camera)
        body = scene.object_bodies[spec.name]
        label = int(body.index())
        seen = frame.label == label
        # Wholly in view: enough pixels, none on the image border.
        if seen.sum() < MIN_OBJECT_PIXELS or seen[[0, -1], :].any() or seen[:, [0, -1]].any():
            return None
        frame = self._sensor_faults(frame, job, attempt)
        if cfg.perceivable_fraction > 0 and not _perceivable(frame, seen, cfg.perceivable_fraction):
            return None
        X_WO = scene.X_WO_initial[spec.name]
        targets = grasp_targets(spec, X_WO, frame.X_WC, scene.table_top_z, self.config.rule)
        solver = DemonstrationSolver(
            scene,
            diagram,
            context,
            self.config.rule,
            seed=int(rng.integers(1 << 31)),
            warm_starts=self.warm,
        )
        demo = solver.solve(targets)
        self.first_try.append(demo.success and demo.attempts == 1)
        if not demo.success:
            return None
        plant = scene.plant
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetPositions(plant_context, demo.q)
        X_CF = hand_frames_in_camera(plant, scene.r2.model, plant_context, frame.X_WC)
        p = {n: X_CF[n][:3, 3] for n in (HAND_FRAME, THUMB_TIP, INDEX_TIP)}
        joint_names, q = r2_joint_positions(plant, scene.r2.model, plant_context)
        scene_objects = [
            {
                "instance": inst,
                "name": s.name,
                "type": s.grasp_type,
                "X_WO": scene.X_WO_initial[inst].GetAsMatrix4().tolist(),
                "label": int(scene.object_bodies[inst].index()),
            }
            for inst, s in scene.object_specs.items()
        ]
        return GraspRecord(
            record_id=f"{job.split}/{job.target}/{job.index:02d}",
            split=job.split,
            object_name=spec.name,
            object_type=spec.grasp_type,
            frame=frame,
            X_WO=X_WO,
            q=q,
            joint_names=joint_names,
            X_CF=X_CF,
            p_CH=p[HAND_FRAME],
            p_CT=p[THUMB_TIP],
            p_CI=p[INDEX_TIP],
            object_label=label,
            lights=lights_as_dicts(scenario.lights),
            scene_objects=scene_objects,
            seed=int(scenario.seed),
            demo_attempts=demo.attempts,
            demo_min_distance=demo.min_distance,
        )

    def _sensor_faults(self, frame: RgbdFrame, job: _Job, attempt: int) -> RgbdFrame:
        """The frame as a real camera would give it: exposure on the colour, faults on the
        depth. Each from its own generator (see ``make_record``)."""
        cfg = self.config
        depth, color = frame.depth, frame.color
        if cfg.depth_noise.enabled:
            # Dark-surface dropouts follow the surface's albedo: the rendered colour, before
            # the colour camera's exposure.
            rng = _part_rng(job, attempt, 1)
            depth = apply_depth_noise(frame.depth, frame.color, frame.K, rng, cfg.depth_noise)
        if cfg.appearance.exposure:
            color = apply_exposure(frame.color, _part_rng(job, attempt, 2), cfg.appearance)
        if depth is frame.depth and color is frame.color:
            return frame
        return dataclasses.replace(frame, color=color, depth=depth)


def _part_rng(job: _Job, attempt: int, part: int) -> np.random.Generator:
    """The generator of one realism part (``part``) of one attempt at a record."""
    return np.random.default_rng([*job.seed, attempt, part])


def _perceivable(frame: RgbdFrame, target: np.ndarray, fraction: float) -> bool:
    """Whether the default table removal finds at least ``fraction`` of the target mask."""
    from drake_hiergrasp.perception.segmentation import segment_object

    try:
        seg = segment_object(frame)
    except (FrameError, SceneError):
        return False
    return bool(seg.mask[target].mean() >= fraction)


def _height(spec, upright: str) -> float:
    axis = {"+z": 2, "-z": 2, "+x": 0, "-x": 0, "+y": 1, "-y": 1}[upright]
    return 2 * float(spec.half_extents()[axis])


def _with_object_sets(scenario: Scenario, *sets, texture_style: str = "") -> Scenario:
    """A scenario whose object set is the union of ``sets`` (written to a cache file), with
    every object's texture style set to ``texture_style`` when it is given."""
    import yaml

    merged = {}
    for s in sets:
        merged.update(s)
    if texture_style:
        merged = {
            n: dataclasses.replace(
                spec, texture=dataclasses.replace(spec.texture, style=texture_style)
            )
            for n, spec in merged.items()
        }
    key = "_".join(sorted(merged)) + (f":{texture_style}" if texture_style else "")
    import hashlib

    path = cache_dir("object_sets") / (hashlib.sha256(key.encode()).hexdigest()[:16] + ".yaml")
    if not path.exists():
        objs = [dataclasses.asdict(spec) for spec in merged.values()]
        path.write_text(yaml.safe_dump({"objects": objs}, sort_keys=False))
    return dataclasses.replace(scenario, object_set=str(path))


def hand_frame_names(plant, model) -> list[str]:
    """Every R2 body from the wrist down (the hand's joint frames), plus the palm."""
    names = []
    for i in plant.GetBodyIndices(model):
        name = plant.get_body(i).name()
        if name.startswith(
            (
                "left_wrist_yaw",
                "left_palm",
                "left_thumb",
                "left_index",
                "left_middle",
                "left_ring",
                "left_little",
            )
        ):
            names.append(name)
    return names


def hand_frames_in_camera(plant, model, plant_context, X_WC) -> dict[str, np.ndarray]:
    """4x4 pose in the camera frame C of every hand frame (``hand_frame_names``) at the
    plant context's configuration."""
    X_CW = X_WC.inverse()
    return {
        n: (X_CW @ plant.GetFrameByName(n).CalcPoseInWorld(plant_context)).GetAsMatrix4()
        for n in hand_frame_names(plant, model)
    }


def r2_joint_positions(plant, model, context) -> tuple[list[str], np.ndarray]:
    """Names and angles of R2's single-DOF joints."""
    names, values = [], []
    for i in plant.GetJointIndices(model):
        joint = plant.get_joint(i)
        if joint.num_positions() == 1:
            names.append(joint.name())
            values.append(joint.GetOnePosition(context))
    return names, np.array(values)


def record_worker(config: DatasetConfig) -> DatasetGenerator:
    """``setup`` of a dataset worker (``drake_hiergrasp.jobs``): a generator, once per
    process."""
    return DatasetGenerator(config)


def record_job(gen: DatasetGenerator, job: dict) -> dict:
    """``work`` of a dataset worker: one record (``make_record``: from a cold IK start, so
    a record does not depend on which worker made it)."""
    n = len(gen.first_try)
    record = gen.make_record(_Job(**job))
    return {"record": record, "first_try": gen.first_try[n:]}


def _made_elsewhere(config: DatasetConfig, jobs: list[_Job], runner, progress: bool):
    """The records of ``jobs`` made on ``runner``'s workers (local processes or Ray), in
    order, and the IK first-try flags."""
    out = run_jobs(
        [Job(f"{j.split}/{j.target}/{j.index}", dataclasses.asdict(j)) for j in jobs],
        record_job,
        dataclasses.replace(runner, progress=progress),
        setup=record_worker,
        shared=(config,),
        desc="dataset",
        json_results=False,
    )
    failed = [o for o in out.values() if not o.ok]
    if failed:
        raise SceneError(f"dataset record {failed[0].id} failed: {failed[0].error}")
    first_try = [f for o in out.values() for f in o.result["first_try"]]
    return (o.result["record"] for o in out.values()), first_try


def generate(
    config: DatasetConfig, path, overwrite: bool = False, progress: bool = True, runner=None
) -> dict:
    """Builds the dataset file; returns a summary (counts, IK first-try rate). ``runner``
    (``drake_hiergrasp.jobs.Runner``; None: here, one record after the other) makes the
    records in worker processes or on Ray; each record is made from a cold IK start, so
    every build of a configuration gives the same records, wherever they are made. Records
    are written to the file as they are made (``DatasetWriter.append``), and nothing of a
    record is kept once it is written, so memory does not grow with the dataset's size
    (made on workers, the records pass through the driver as they arrive)."""
    import time
    from pathlib import Path

    if Path(path).exists() and not overwrite:
        raise FileExistsError(
            f"dataset {path} already exists; choose another path or pass --force to replace it"
        )
    jobs = plan_jobs(config)
    t0 = time.perf_counter()
    if runner is not None and (runner.ray or runner.workers > 0):
        records, first_try = _made_elsewhere(config, jobs, runner, progress)
    else:
        gen = DatasetGenerator(config)
        first_try = gen.first_try
        records = (
            gen.make_record(job)
            for job in tqdm(jobs, desc="dataset", unit="record", disable=not progress)
        )
    writer = None
    try:
        for record in records:
            if writer is None:
                writer = DatasetWriter(
                    path,
                    dataclasses.asdict(config),
                    record.joint_names,
                    list(record.X_CF),
                    record.frame.depth.shape,
                    overwrite=overwrite,
                )
            writer.append(record)
            # Each record's scene (plant, scene graph, renderer, IK program) is freed only by
            # the cycle collector, which counts Python objects, not the memory they hold: run
            # it, or the builder's memory grows with every record.
            del record
            gc.collect()
        if writer is None:
            raise SceneError("the dataset configuration asks for no records")
        out = writer.close()
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    seconds = time.perf_counter() - t0
    return {
        "path": str(out),
        "records": len(jobs),
        "seconds": seconds,
        "ik_first_try_rate": float(np.mean(first_try)) if first_try else 0.0,
    }


__all__ = [
    "DatasetConfig",
    "DatasetGenerator",
    "demo_config",
    "generate",
    "plan_jobs",
    "small_config",
    "without_realism",
]
