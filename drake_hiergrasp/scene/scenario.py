"""The scenario: one configuration object for a whole table-top scene, YAML-loadable.

In the style of Drake's ``hardware_sim.py``: a dataclass is the schema, its defaults are the
paper's set-up, a YAML file goes on top (``load_scenario``), then optional YAML text on top
of that. Drake's own config structs are reused: ``CameraConfig`` for the head camera,
``LightParameter`` for lights and ``MultibodyPlantConfig`` for the physics.
"""

import copy
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load_typed
from pydrake.geometry import LightParameter, Rgba
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import CameraConfig

from drake_hiergrasp.errors import check_name, is_finite_number
from drake_hiergrasp.paths import MODELS_DIR
from drake_hiergrasp.robot.r2 import HAND_CONTACTS, R2Config
from drake_hiergrasp.scene.objects import SceneError, _first_line

UPRIGHT_AXES = ("+z", "-z", "+x", "-x", "+y", "-y")


@dataclass
class PlacedObject:
    """An object of the scenario's object set, resting on the table."""

    name: str = ""
    """Name in the object set."""
    xy: list[float] = field(default_factory=lambda: [0.58, 0.20])
    """Position of the object's centre on the table, world x and y (m)."""
    yaw_deg: float = 0.0
    """Rotation about the vertical (deg); at 0 the object's front (its -x face, with the
    brand label) faces the robot."""
    upright: str = "+z"
    """Which object axis points up: +z (as modelled), or -z, +x, -x, +y, -y (cuboids laid
    on another face)."""
    instance_name: str = ""
    """Model-instance name, when the same object appears twice (default: its name)."""


@dataclass
class TableConfig:
    """The table: a box whose top is ``height_below_camera`` below the head camera."""

    center_xy: list[float] = field(default_factory=lambda: [0.70, 0.15])
    """World x, y of the table's centre (m)."""
    size: list[float] = field(default_factory=lambda: [0.70, 1.00, 0.04])
    """Length (x), width (y), thickness (m)."""
    height_below_camera: float = 0.70
    """Vertical distance from the head camera down to the table top (m) (paper: 70 cm)."""
    friction: float = 0.8
    color: list[float] = field(default_factory=lambda: [0.78, 0.64, 0.47])
    """Used by meshcat; the head camera sees ``texture``."""
    texture: str = "wood"
    """What cameras see on the table top: wood, photo or plain
    (``scene.appearance.table_texture``)."""
    texture_seed: int = 0
    """Variant of ``texture`` (wood with seed 0: the original light wood)."""
    working_area: list[float] = field(default_factory=lambda: [0.50, 0.66, 0.06, 0.34])
    """[x_min, x_max, y_min, y_max] (m): where R2's left hand can grasp objects and the
    head camera sees them."""


@dataclass
class RoomConfig:
    """Visual-only surroundings that cameras see beyond the table: a floor and a wall
    (neither by default: cameras then see the background colour there)."""

    floor: str = ""
    """Texture kind of the floor at z = 0 (wood, photo or plain); empty: no floor."""
    floor_seed: int = 0
    wall: str = ""
    """Texture kind of a wall facing the robot beyond the table; empty: no wall."""
    wall_seed: int = 0
    wall_distance: float = 1.0
    """From the table's far edge (its +x side) to the wall (m)."""


def default_lights() -> list[LightParameter]:
    """A key light from the camera's side (lights from behind turn visible faces black)
    and a fill light from above."""
    return [
        LightParameter(
            type="directional",
            color=Rgba(1.0, 0.98, 0.95),
            intensity=0.8,
            direction=[0.0, 0.0, 1.0],
            frame="camera",
        ),
        LightParameter(
            type="directional",
            color=Rgba(0.95, 0.95, 1.0),
            intensity=0.6,
            direction=[0.3, -0.2, -1.0],
            frame="world",
        ),
        LightParameter(
            type="directional",
            color=Rgba(1.0, 1.0, 1.0),
            intensity=0.25,
            direction=[-1.0, 0.3, -0.3],
            frame="world",
        ),
    ]


def default_camera() -> CameraConfig:
    """Asus Xtion-like: 640x480, 57 deg horizontal field of view, depth 0.1 .. 5 m."""
    return CameraConfig(
        name="head_camera",
        width=640,
        height=480,
        focal=CameraConfig.FovDegrees(x=57.0),
        clipping_near=0.01,
        clipping_far=10.0,
        z_near=0.1,
        z_far=5.0,
        renderer_name="vtk",
        background=Rgba(0.55, 0.6, 0.65, 1.0),
        rgb=True,
        depth=True,
        label=True,
    )


def default_plant_config() -> MultibodyPlantConfig:
    """Discrete SAP plant (needed for the hand's couplers) with hydroelastic contact."""
    return MultibodyPlantConfig(
        time_step=0.002,
        discrete_contact_approximation="sap",
        contact_model="hydroelastic_with_fallback",
    )


@dataclass
class Scenario:
    """Everything needed to build one table-top scene with R2 and its head camera."""

    object_set: str = "training"
    """Name of a file in ``models/objects`` (without .yaml) or a path to one."""
    objects: list[PlacedObject] = field(default_factory=list)
    r2: R2Config = field(default_factory=R2Config)
    table: TableConfig = field(default_factory=TableConfig)
    room: RoomConfig = field(default_factory=RoomConfig)
    camera: CameraConfig = field(default_factory=default_camera)
    """The head camera. It is mounted on R2's ``asus_rgb_optical_frame``; ``X_PB`` is the
    sensor's pose in that frame (identity by default)."""
    lights: list[LightParameter] = field(default_factory=default_lights)
    plant_config: MultibodyPlantConfig = field(default_factory=default_plant_config)
    background: list[float] = field(default_factory=list)
    """RGB in [0, 1] that cameras see where there is no geometry; empty: the renderer's
    default (light blue). (The renderer is shared, so ``camera.background`` is not used.)"""
    seed: int = 0
    """Seed recorded with the scene (the dataset generator draws poses and lights from it)."""


def load_scenario(
    filename: str | Path | None = None, text: str | None = None, defaults: Scenario | None = None
) -> Scenario:
    """A scenario from the dataclass defaults, then ``filename``, then YAML ``text``.

    A bare name (``"default"``) means ``models/scenarios/<name>.scenario.yaml``.
    Raises ``SceneError`` naming the file and field on malformed YAML.
    """
    scenario = copy.deepcopy(defaults) if defaults else Scenario()
    if filename is not None:
        path = Path(filename)
        if path.suffix not in (".yaml", ".yml"):
            path = MODELS_DIR / "scenarios" / f"{filename}.scenario.yaml"
        if not path.is_file():
            raise SceneError(f"scenario '{filename}': no file {path}")
        try:
            scenario = yaml_load_typed(filename=str(path), defaults=scenario)
        except Exception as e:
            raise SceneError(f"scenario {path}: {_first_line(e)}") from None
        validate_scenario(scenario, f"scenario {path}")
    if text:
        try:
            scenario = yaml_load_typed(data=text, defaults=scenario)
        except Exception as e:
            raise SceneError(f"scenario text: {_first_line(e)}") from None
        validate_scenario(scenario, "scenario text (--set)")
    return scenario


CONTACT_MODELS = ("point", "hydroelastic", "hydroelastic_with_fallback")
DISCRETE_APPROXIMATIONS = ("", "tamsi", "sap", "similar", "lagged")
LIGHT_TYPES = ("point", "spot", "directional")
LIGHT_FRAMES = ("world", "camera")


def _finite(v, n: int | None, where: str, lo: float = -np.inf, hi: float = np.inf):
    """``v`` (a number, or a list of ``n`` numbers) finite and within [lo, hi]."""
    values = [v] if n is None else v
    if n is not None and (not isinstance(v, list | tuple) or len(v) != n):
        raise SceneError(f"{where} must be {n} numbers, got {v!r}")
    for x in values:
        if not is_finite_number(x):
            raise SceneError(f"{where} must be finite numbers, got {v!r}")
        if not lo <= x <= hi:
            raise SceneError(f"{where} is {v!r}, out of range [{lo:g}, {hi:g}]")


def validate_scenario(s: Scenario, where: str = "scenario") -> None:
    """Raises ``SceneError`` naming the field for values Drake (or the scene) would reject
    later with a less helpful message."""
    if not isinstance(s.object_set, str) or not s.object_set:
        raise SceneError(f"{where}: 'object_set' must name an object set")
    if Path(s.object_set).suffix not in (".yaml", ".yml"):
        check_name(s.object_set, f"{where}: object_set", SceneError)
    for i, o in enumerate(s.objects):
        w = f"{where}: objects[{i}]"
        check_name(o.name, f"{w}.name", SceneError)
        if o.instance_name:
            check_name(o.instance_name, f"{w}.instance_name", SceneError)
        _finite(o.xy, 2, f"{w}.xy", -10, 10)
        _finite(o.yaw_deg, None, f"{w}.yaw_deg", -3600, 3600)
        if o.upright not in UPRIGHT_AXES:
            raise SceneError(f"{w}.upright is {o.upright!r}; use one of {UPRIGHT_AXES}")
    t = s.table
    _finite(t.center_xy, 2, f"{where}: table.center_xy", -10, 10)
    _finite(t.size, 3, f"{where}: table.size", 0.001, 10)
    lo = np.array(t.center_xy) - np.array(t.size[:2]) / 2
    hi = np.array(t.center_xy) + np.array(t.size[:2]) / 2
    for i, o in enumerate(s.objects):
        if not ((lo <= np.array(o.xy)).all() and (np.array(o.xy) <= hi).all()):
            raise SceneError(
                f"{where}: objects[{i}].xy {list(o.xy)} is off the table (x {lo[0]:.2f} .. "
                f"{hi[0]:.2f}, y {lo[1]:.2f} .. {hi[1]:.2f} m)"
            )
    _finite(t.height_below_camera, None, f"{where}: table.height_below_camera", 0.05, 5)
    _finite(t.friction, None, f"{where}: table.friction", 0.05, 2)
    _finite(t.color, 3, f"{where}: table.color", 0, 1)
    _finite(t.working_area, 4, f"{where}: table.working_area", -10, 10)
    wa = t.working_area
    if not (wa[0] < wa[1] and wa[2] < wa[3]):
        raise SceneError(f"{where}: table.working_area {wa} must be [x_min, x_max, y_min, y_max]")
    for i, light in enumerate(s.lights):
        w = f"{where}: lights[{i}]"
        if light.type not in LIGHT_TYPES:
            raise SceneError(f"{w}.type is {light.type!r}; use one of {LIGHT_TYPES}")
        if light.frame not in LIGHT_FRAMES:
            raise SceneError(f"{w}.frame is {light.frame!r}; use one of {LIGHT_FRAMES}")
        _finite(light.intensity, None, f"{w}.intensity", 0, 1e3)
        _finite(list(light.color.rgba), 4, f"{w}.color", 0, 1)
        _finite(list(light.direction), 3, f"{w}.direction")
        _finite(list(light.position), 3, f"{w}.position")
        _finite(list(light.attenuation_values), 3, f"{w}.attenuation_values", 0)
        _finite(light.cone_angle, None, f"{w}.cone_angle", 0, 90)
        if light.type != "point" and np.linalg.norm(light.direction) < 1e-9:
            raise SceneError(f"{w}.direction must not be zero")
    pc = s.plant_config
    if pc.contact_model not in CONTACT_MODELS:
        raise SceneError(
            f"{where}: plant_config.contact_model is {pc.contact_model!r}; use one of "
            f"{CONTACT_MODELS}"
        )
    if pc.discrete_contact_approximation not in DISCRETE_APPROXIMATIONS:
        raise SceneError(
            f"{where}: plant_config.discrete_contact_approximation is "
            f"{pc.discrete_contact_approximation!r}; use one of {DISCRETE_APPROXIMATIONS}"
        )
    _finite(pc.time_step, None, f"{where}: plant_config.time_step", 1e-5, 0.1)
    _finite(pc.penetration_allowance, None, f"{where}: plant_config.penetration_allowance", 0)
    _finite(pc.stiction_tolerance, None, f"{where}: plant_config.stiction_tolerance", 0)
    c = s.camera
    w = f"{where}: camera"
    _finite(c.width, None, f"{w}.width", 1, 8192)
    _finite(c.height, None, f"{w}.height", 1, 8192)
    try:
        fx, fy = c.focal_x(), c.focal_y()
    except Exception as e:  # Drake validates the focal spec here
        raise SceneError(f"{w}.focal: {_first_line(e)}") from None
    _finite([fx, fy], 2, f"{w}.focal (pixels)", 1e-6)
    _finite([c.clipping_near, c.clipping_far], 2, f"{w}.clipping", 1e-6)
    _finite([c.z_near, c.z_far], 2, f"{w}.z_near, z_far", 1e-6)
    if not (c.clipping_near < c.clipping_far and c.z_near < c.z_far):
        raise SceneError(f"{w}: clipping_near < clipping_far and z_near < z_far are required")
    # What else Drake checks, asked now rather than when the scene is built.
    try:
        c.MakeCameras()
    except Exception as e:
        raise SceneError(f"{w}: {_first_line(e)}") from None
    try:
        AddMultibodyPlant(pc, DiagramBuilder())
    except Exception as e:
        raise SceneError(f"{where}: plant_config: {_first_line(e)}") from None
    _finite(list(s.r2.neck_deg), 3, f"{where}: r2.neck_deg", -360, 360)
    _finite(list(s.r2.arm_initial), len(s.r2.arm_initial), f"{where}: r2.arm_initial", -10, 10)
    _finite(list(s.r2.hand_initial), len(s.r2.hand_initial), f"{where}: r2.hand_initial", -10, 10)
    if s.r2.hand_contact not in HAND_CONTACTS:
        raise SceneError(
            f"{where}: r2.hand_contact is {s.r2.hand_contact!r}; use one of {HAND_CONTACTS}"
        )
