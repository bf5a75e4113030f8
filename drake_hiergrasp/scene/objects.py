"""Declarative objects: the YAML schema of an object set, its validation, and adding an
object to a MultibodyPlant as a free body with primitive collision geometry and a textured
visual mesh.

An object set file (``models/objects/*.yaml``) looks like::

    objects:
      - name: maxwell_can          # unique, snake_case
        shape: cylinder            # cuboid | cylinder | sphere | ellipsoid
        size: [0.100, 0.125]       # cuboid [x, y, z]; cylinder [diameter, height];
                                   # sphere [diameter]; ellipsoid [x, y, z] diameters (m)
        mass: 0.35                 # kg
        friction: 0.9              # Coulomb coefficient, static = dynamic
        texture: {seed: 3, colors: [[0.1, 0.2, 0.6]], text: "Maxwell"}
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_load_typed
from pydrake.geometry import (
    AddCompliantHydroelasticProperties,
    AddContactMaterial,
    Box,
    Cylinder,
    Ellipsoid,
    GeometryInstance,
    MakePhongIllustrationProperties,
    Mesh,
    PerceptionProperties,
    ProximityProperties,
    Rgba,
    Sphere,
)
from pydrake.math import RigidTransform
from pydrake.multibody.plant import CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import SpatialInertia, UnitInertia

from drake_hiergrasp.errors import SceneError, check_name
from drake_hiergrasp.paths import MODELS_DIR
from drake_hiergrasp.scene import textures

SHAPES = ("cuboid", "cylinder", "sphere", "ellipsoid")
SIZE_LENGTHS = {"cuboid": 3, "cylinder": 2, "sphere": 1, "ellipsoid": 3}
OBJECT_HYDROELASTIC_MODULUS = 5e6  # Pa; stiffer than R2's compliant fingers and palm
MESH_RESOLUTION_HINT = 0.005  # m


@dataclass
class TextureSpec:
    """Procedural label texture of an object."""

    seed: int = 0
    """Seed of the label's layout and (when ``colors`` is empty) palette."""
    colors: list[list[float]] = field(default_factory=list)
    """Up to three RGB colours in [0, 1]: background, band, print."""
    text: str = ""
    """Brand text printed on the label (default: the object's name)."""
    style: str = "labels"
    """"labels": the original procedural labels, every lid the same disc (a texture
    shortcut for learned features: they fire on the lid, not on the shape); "varied":
    each face its own
    content (photographs and label kinds, see ``scene.appearance``). The dataset generator
    overrides it (``DatasetConfig.object_textures``); simulated trials of a model should
    use the style its dataset was rendered with."""


@dataclass
class ObjectSpec:
    """One object type: geometry, mass, friction and look."""

    name: str = ""
    shape: str = "cuboid"
    size: list[float] = field(default_factory=list)
    """cuboid [x, y, z]; cylinder [diameter, height]; sphere [diameter];
    ellipsoid [x, y, z] diameters; metres."""
    mass: float = 0.2
    """kg"""
    friction: float = 0.9
    """Coulomb friction coefficient (static = dynamic)."""
    texture: TextureSpec = field(default_factory=TextureSpec)
    category: str = ""
    """Grasp type the object belongs to: 'cylinder', 'cuboid' or 'distractor'
    (default: its shape for cuboids and cylinders, else 'distractor')."""

    @property
    def grasp_type(self) -> str:
        if self.category:
            return self.category
        return self.shape if self.shape in ("cuboid", "cylinder") else "distractor"

    def half_extents(self) -> np.ndarray:
        """Half sizes along the object's x, y, z axes (m)."""
        s = self.size
        if self.shape == "cylinder":
            return np.array([s[0] / 2, s[0] / 2, s[1] / 2])
        if self.shape == "sphere":
            return np.array([s[0] / 2] * 3)
        return np.asarray(s, float) / 2


@dataclass
class ObjectSet:
    """The content of an object-set YAML file."""

    objects: list[ObjectSpec] = field(default_factory=list)


def validate_object(spec: ObjectSpec, where: str = "object") -> None:
    """Raises ``SceneError`` naming the field when ``spec`` is not a usable object."""
    w = f"{where} '{spec.name}'" if spec.name else where
    if not spec.name:
        raise SceneError(f"{where}: 'name' is required")
    check_name(spec.name, f"{where}: name", SceneError)  # it names cache files
    if not isinstance(spec.texture.seed, int) or not 0 <= spec.texture.seed < 2**63:
        raise SceneError(f"{w}: texture seed {spec.texture.seed} must be a non-negative integer")
    if spec.shape not in SHAPES:
        raise SceneError(f"{w}: shape '{spec.shape}' is unknown; use one of {SHAPES}")
    n = SIZE_LENGTHS[spec.shape]
    if len(spec.size) != n or not all(np.isfinite(spec.size)):
        raise SceneError(f"{w}: a {spec.shape} needs size with {n} numbers, got {spec.size}")
    if min(spec.size) <= 0.005 or max(spec.size) > 0.6:
        raise SceneError(f"{w}: size {spec.size} m is out of range (0.005 m .. 0.6 m)")
    if not np.isfinite(spec.mass) or not 0.001 <= spec.mass <= 20:
        raise SceneError(f"{w}: mass {spec.mass} kg is out of range (0.001 .. 20 kg)")
    if not 0.05 <= spec.friction <= 2.0:
        raise SceneError(f"{w}: friction {spec.friction} is out of range (0.05 .. 2)")
    if spec.grasp_type not in ("cuboid", "cylinder", "distractor"):
        raise SceneError(f"{w}: category '{spec.category}' must be cuboid, cylinder or distractor")
    if spec.texture.style not in textures.STYLES:
        raise SceneError(
            f"{w}: texture style '{spec.texture.style}' must be one of {textures.STYLES}"
        )
    for c in spec.texture.colors:
        if len(c) != 3 or not all(np.isfinite(c)) or min(c) < 0 or max(c) > 1:
            raise SceneError(f"{w}: texture colour {c} must be 3 numbers in [0, 1]")


def object_set_path(name_or_path: str) -> Path:
    """``models/objects/<name>.yaml`` for a bare name, else the path itself."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml"):
        return p
    return MODELS_DIR / "objects" / f"{name_or_path}.yaml"


def load_object_set(name_or_path: str) -> dict[str, ObjectSpec]:
    """Reads and validates an object set; returns its objects by name."""
    path = object_set_path(name_or_path)
    if not path.is_file():
        raise SceneError(f"object set '{name_or_path}': no file {path}")
    try:
        data = yaml_load_typed(schema=ObjectSet, filename=str(path))
    except Exception as e:  # yaml_load_typed raises RuntimeError with the offending node
        raise SceneError(f"object set {path}: {_first_line(e)}") from None
    out: dict[str, ObjectSpec] = {}
    for i, spec in enumerate(data.objects):
        validate_object(spec, f"{path.name}: objects[{i}]")
        if spec.name in out:
            raise SceneError(f"{path.name}: object name '{spec.name}' appears twice")
        out[spec.name] = spec
    if not out:
        raise SceneError(f"object set {path} has no objects")
    return out


def _first_line(e: Exception) -> str:
    return str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__


def _collision_shape(spec: ObjectSpec):
    s = spec.size
    if spec.shape == "cuboid":
        return Box(*s)
    if spec.shape == "cylinder":
        return Cylinder(s[0] / 2, s[1])
    if spec.shape == "sphere":
        return Sphere(s[0] / 2)
    return Ellipsoid(s[0] / 2, s[1] / 2, s[2] / 2)


def _unit_inertia(spec: ObjectSpec) -> UnitInertia:
    s = spec.size
    if spec.shape == "cuboid":
        return UnitInertia.SolidBox(*s)
    if spec.shape == "cylinder":
        return UnitInertia.SolidCylinder(s[0] / 2, s[1], [0, 0, 1])
    if spec.shape == "sphere":
        return UnitInertia.SolidSphere(s[0] / 2)
    return UnitInertia.SolidEllipsoid(s[0] / 2, s[1] / 2, s[2] / 2)


def _visual_shape(spec: ObjectSpec):
    t = spec.texture
    if spec.shape == "cuboid":
        return Mesh(
            str(
                textures.textured_box_obj(
                    spec.name, t.seed, tuple(spec.size), t.colors or None, t.text, t.style
                )
            )
        )
    if spec.shape == "cylinder":
        return Mesh(
            str(
                textures.textured_cylinder_obj(
                    spec.name,
                    t.seed,
                    spec.size[0] / 2,
                    spec.size[1],
                    t.colors or None,
                    t.text,
                    style=t.style,
                )
            )
        )
    return _collision_shape(spec)


def add_object(plant: MultibodyPlant, spec: ObjectSpec, instance_name: str | None = None):
    """Adds ``spec`` as a free rigid body in its own model instance; returns the body.

    Collision: the primitive, compliant hydroelastic (5e6 Pa) with point-contact fallback.
    Visual: a textured OBJ for cuboids and cylinders (same shape), a coloured primitive
    otherwise. The body frame is at the geometric centre.
    """
    name = instance_name or spec.name
    model = plant.AddModelInstance(name)
    body = plant.AddRigidBody(
        name, model, SpatialInertia(spec.mass, np.zeros(3), _unit_inertia(spec))
    )
    shape = _collision_shape(spec)
    props = ProximityProperties()
    AddContactMaterial(
        dissipation=5.0,
        point_stiffness=3e4,
        friction=CoulombFriction(spec.friction, spec.friction),
        properties=props,
    )
    AddCompliantHydroelasticProperties(MESH_RESOLUTION_HINT, OBJECT_HYDROELASTIC_MODULUS, props)
    plant.RegisterCollisionGeometry(body, RigidTransform(), shape, f"{name}_collision", props)

    visual = _visual_shape(spec)
    color = spec.texture.colors[0] if spec.texture.colors else [0.7, 0.5, 0.3]
    gi = GeometryInstance(RigidTransform(), visual, f"{name}_visual")
    illus = MakePhongIllustrationProperties(
        np.r_[color, 1.0] if not isinstance(visual, Mesh) else np.array([1.0, 1.0, 1.0, 1.0])
    )
    gi.set_illustration_properties(illus)
    perception = PerceptionProperties()
    if not isinstance(visual, Mesh):  # meshes bring their own material and texture
        perception.AddProperty("phong", "diffuse", Rgba(*color, 1))
    gi.set_perception_properties(perception)
    plant.RegisterVisualGeometry(body, gi)
    return body


__all__ = [
    "ObjectSet",
    "ObjectSpec",
    "SceneError",
    "TextureSpec",
    "add_object",
    "load_object_set",
    "validate_object",
]
