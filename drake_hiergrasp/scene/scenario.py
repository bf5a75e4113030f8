"""The scenario: one configuration object for a whole table-top scene, YAML-loadable.

In the style of Drake's ``hardware_sim.py``: a dataclass is the schema, its defaults are the
paper's set-up, a YAML file goes on top (``load_scenario``), then optional YAML text on top
of that. Drake's own config structs are reused: ``CameraConfig`` for the head camera,
``LightParameter`` for lights and ``MultibodyPlantConfig`` for the physics.
"""

import copy
from dataclasses import dataclass, field
from pathlib import Path

from pydrake.common.yaml import yaml_load_typed
from pydrake.geometry import LightParameter, Rgba
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.sensors import CameraConfig

from drake_hiergrasp.paths import MODELS_DIR
from drake_hiergrasp.robot.r2 import R2Config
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
    if text:
        try:
            scenario = yaml_load_typed(data=text, defaults=scenario)
        except Exception as e:
            raise SceneError(f"scenario text: {_first_line(e)}") from None
    return scenario
