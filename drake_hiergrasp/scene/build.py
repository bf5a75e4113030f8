"""Building the table-top scene in a MultibodyPlant: R2, the table, the objects, the renderer.

``build_scene`` reads like the scene itself: plant and scene graph, the robot, the table
at 70 cm below the head camera, the objects resting on it, the renderer with the
scenario's lights, then checks (objects on the table and not intersecting, the camera sees
the table). Sensors are added by ``drake_hiergrasp.sensing.rgbd``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import (
    AddContactMaterial,
    AddRigidHydroelasticProperties,
    Box,
    CollisionFilterDeclaration,
    GeometryInstance,
    GeometrySet,
    MakePhongIllustrationProperties,
    MakeRenderEngineVtk,
    PerceptionProperties,
    ProximityProperties,
    RenderEngineVtkParams,
    Rgba,
    SceneGraph,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.systems.framework import DiagramBuilder

from drake_hiergrasp.geometry import convex_hull
from drake_hiergrasp.robot.r2 import (
    CAMERA_FRAME,
    R2Config,
    R2Handles,
    add_r2,
    set_default_r2_positions,
)
from drake_hiergrasp.scene.appearance import table_texture
from drake_hiergrasp.scene.camera import check_camera_sees_table
from drake_hiergrasp.scene.objects import ObjectSpec, SceneError, add_object, load_object_set
from drake_hiergrasp.scene.scenario import (
    UPRIGHT_AXES,
    PlacedObject,
    RoomConfig,
    Scenario,
    TableConfig,
)

RENDERER = "vtk"


@dataclass
class Scene:
    """Handles to a built (finalized) scene; the diagram itself is not built yet."""

    scenario: Scenario
    builder: DiagramBuilder
    plant: MultibodyPlant
    scene_graph: SceneGraph
    r2: R2Handles
    table_top_z: float
    object_specs: dict[str, ObjectSpec] = field(default_factory=dict)
    """By instance name: the spec of each object in the scene."""
    object_bodies: dict = field(default_factory=dict)
    """By instance name: each object's body."""
    X_WO_initial: dict[str, RigidTransform] = field(default_factory=dict)
    """By instance name: each object's initial pose."""


def camera_pose_in_world(r2_config: R2Config) -> RigidTransform:
    """X_WC of the head camera's optical frame for a neck pose (no scene needed)."""
    plant = MultibodyPlant(0.0)
    add_r2(plant, r2_config)
    plant.Finalize()
    return plant.GetFrameByName(CAMERA_FRAME).CalcPoseInWorld(plant.CreateDefaultContext())


def table_top_height(scenario: Scenario) -> float:
    """World z of the table top: ``height_below_camera`` under the head camera."""
    return float(
        camera_pose_in_world(scenario.r2).translation()[2] - scenario.table.height_below_camera
    )


def add_table(plant: MultibodyPlant, table: TableConfig, top_z: float) -> None:
    """A rigid box welded to the world, its top at ``top_z``, textured for cameras."""
    if len(table.size) != 3 or min(table.size) <= 0:
        raise SceneError(f"table.size must be 3 positive lengths (m), got {table.size}")
    if len(table.center_xy) != 2:
        raise SceneError(f"table.center_xy must be [x, y] (m), got {table.center_xy}")
    if top_z - table.size[2] < 0.05:
        raise SceneError(
            f"table.height_below_camera = {table.height_below_camera} m puts the table top "
            f"at z = {top_z:.3f} m, below the floor; use a smaller value"
        )
    box = Box(*table.size)
    X_WT = RigidTransform([*table.center_xy, top_z - table.size[2] / 2])
    body = plant.world_body()
    props = ProximityProperties()
    AddContactMaterial(
        dissipation=5.0,
        point_stiffness=1e5,
        friction=CoulombFriction(table.friction, table.friction),
        properties=props,
    )
    AddRigidHydroelasticProperties(0.01, props)
    plant.RegisterCollisionGeometry(body, X_WT, box, "table_collision", props)
    gi = GeometryInstance(X_WT, box, "table_visual")
    gi.set_illustration_properties(MakePhongIllustrationProperties([*table.color, 1.0]))
    perception = PerceptionProperties()
    perception.AddProperty("phong", "diffuse", Rgba(1, 1, 1, 1))
    try:
        png = table_texture(table.texture, table.texture_seed)
    except ValueError as e:
        raise SceneError(f"table.texture: {e}") from None
    perception.AddProperty("phong", "diffuse_map", str(png))
    gi.set_perception_properties(perception)
    plant.RegisterVisualGeometry(body, gi)
    # Legs, visual only (the table is welded to the world).
    lx, ly = table.size[0] / 2 - 0.04, table.size[1] / 2 - 0.04
    leg = Box(0.04, 0.04, top_z - table.size[2])
    for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        X_WL = RigidTransform(
            [
                table.center_xy[0] + sx * lx,
                table.center_xy[1] + sy * ly,
                (top_z - table.size[2]) / 2,
            ]
        )
        plant.RegisterVisualGeometry(body, X_WL, leg, f"table_leg{i}", [0.4, 0.3, 0.2, 1.0])


def _perception_only(name: str, X: RigidTransform, shape, texture: str, seed: int, tiles=1):
    """A geometry instance that only cameras see (not meshcat, not contact), textured."""
    try:
        png = table_texture(texture, seed, tiles)
    except ValueError as e:
        raise SceneError(f"room.{name}: {e}") from None
    gi = GeometryInstance(X, shape, name)
    perception = PerceptionProperties()
    perception.AddProperty("phong", "diffuse", Rgba(1, 1, 1, 1))
    perception.AddProperty("phong", "diffuse_map", str(png))
    gi.set_perception_properties(perception)
    return gi


def add_room(plant: MultibodyPlant, room: RoomConfig, table: TableConfig) -> None:
    """The room's floor (at z = 0) and wall (beyond the table's far edge), visual only."""
    x_far = table.center_xy[0] + table.size[0] / 2
    if room.floor:
        floor = Box(8.0, 8.0, 0.02)
        X = RigidTransform([table.center_xy[0], table.center_xy[1], -0.01])
        gi = _perception_only("floor", X, floor, room.floor, room.floor_seed, tiles=6)
        plant.RegisterVisualGeometry(plant.world_body(), gi)
    if room.wall:
        if room.wall_distance <= 0:
            raise SceneError(f"room.wall_distance must be positive (m), got {room.wall_distance}")
        wall = Box(0.02, 8.0, 3.0)
        X = RigidTransform([x_far + room.wall_distance + 0.01, table.center_xy[1], 1.5])
        gi = _perception_only("wall", X, wall, room.wall, room.wall_seed, tiles=4)
        plant.RegisterVisualGeometry(plant.world_body(), gi)


_UPRIGHT_ROTATIONS = {
    "+z": RotationMatrix(),
    "-z": RotationMatrix.MakeXRotation(np.pi),
    "+x": RotationMatrix.MakeYRotation(-np.pi / 2),
    "-x": RotationMatrix.MakeYRotation(np.pi / 2),
    "+y": RotationMatrix.MakeXRotation(np.pi / 2),
    "-y": RotationMatrix.MakeXRotation(-np.pi / 2),
}


def object_pose_on_table(
    spec: ObjectSpec, placed: PlacedObject, top_z: float, where: str = "object"
) -> RigidTransform:
    """X_WO of an object resting on the table: ``upright`` axis up, yawed, centred at xy."""
    if placed.upright not in UPRIGHT_AXES:
        raise SceneError(f"{where}: upright '{placed.upright}' must be one of {UPRIGHT_AXES}")
    if spec.shape == "cylinder" and placed.upright not in ("+z", "-z"):
        raise SceneError(
            f"{where}: a cylinder must stand upright (+z or -z), got '{placed.upright}'"
        )
    if len(placed.xy) != 2:
        raise SceneError(f"{where}: xy must be [x, y] (m), got {placed.xy}")
    R_WO = (
        RotationMatrix.MakeZRotation(np.radians(placed.yaw_deg))
        @ _UPRIGHT_ROTATIONS[placed.upright]
    )
    half = spec.half_extents()
    # Height of the centre above the table: half extent along the world-vertical axis.
    up_in_O = R_WO.inverse().multiply(np.array([0.0, 0.0, 1.0]))
    z = top_z + float(np.abs(up_in_O) @ half)
    return RigidTransform(R_WO, [placed.xy[0], placed.xy[1], z])


def placed_object(spec: ObjectSpec, X_WO: RigidTransform) -> PlacedObject:
    """The ``PlacedObject`` (xy, yaw, upright) of a resting pose X_WO: the inverse of
    ``object_pose_on_table``, e.g. to try an object again where a dataset record had it."""
    R = X_WO.rotation().matrix()
    best = max(_UPRIGHT_ROTATIONS, key=lambda u: (R @ _UPRIGHT_ROTATIONS[u].matrix().T)[2, 2])
    Rz = R @ _UPRIGHT_ROTATIONS[best].matrix().T
    yaw = float(np.degrees(np.arctan2(Rz[1, 0], Rz[0, 0])))
    return PlacedObject(
        name=spec.name, xy=[float(v) for v in X_WO.translation()[:2]], yaw_deg=yaw, upright=best
    )


def footprint_corners(spec: ObjectSpec, X_WO: RigidTransform) -> np.ndarray:
    """World xy of the 8 corners of the object's bounding box (4 x 2 after projection)."""
    h = spec.half_extents()
    corners = np.array(
        [[sx * h[0], sy * h[1], sz * h[2]] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    )
    return (X_WO.multiply(corners.T).T)[:, :2]


def _check_on_table(name: str, spec: ObjectSpec, X_WO: RigidTransform, table: TableConfig):
    xy = footprint_corners(spec, X_WO)
    lo = np.array(table.center_xy) - np.array(table.size[:2]) / 2
    hi = np.array(table.center_xy) + np.array(table.size[:2]) / 2
    if (xy < lo - 1e-6).any() or (xy > hi + 1e-6).any():
        raise SceneError(
            f"objects '{name}': xy {np.round(X_WO.translation()[:2], 3).tolist()} puts it "
            f"(partly) off the table, which spans x {lo[0]:.2f}..{hi[0]:.2f}, "
            f"y {lo[1]:.2f}..{hi[1]:.2f} m"
        )


def add_renderer(scene_graph: SceneGraph, scenario: Scenario) -> None:
    """RenderEngineVtk (headless EGL, no display needed) with the scenario's lights and
    background colour."""
    if not scene_graph.HasRenderer(RENDERER):
        params = RenderEngineVtkParams(lights=list(scenario.lights))
        if scenario.background:
            if (
                len(scenario.background) != 3
                or not 0 <= min(scenario.background) <= max(scenario.background) <= 1
            ):
                raise SceneError(
                    f"background must be 3 numbers in [0, 1] (RGB), got {scenario.background}"
                )
            params.default_clear_color = [float(c) for c in scenario.background]
        scene_graph.AddRenderer(RENDERER, MakeRenderEngineVtk(params))


def exclude_robot_self_collisions(
    plant: MultibodyPlant, scene_graph: SceneGraph, r2: R2Handles
) -> None:
    """R2's own links never collide with each other (fingers may touch while closing)."""
    ids = []
    for body_index in plant.GetBodyIndices(r2.model):
        ids += plant.GetCollisionGeometriesForBody(plant.get_body(body_index))
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(GeometrySet(ids))
    )


def build_scene(
    scenario: Scenario,
    builder: DiagramBuilder | None = None,
    plant_config: MultibodyPlantConfig | None = None,
    weld_objects: bool = False,
) -> Scene:
    """Adds the scenario's plant and scene graph to ``builder`` and finalizes the plant.

    With ``weld_objects`` the objects are welded at their poses (for planning: inverse
    kinematics then has only R2's joints as decision variables).

    Raises ``SceneError`` (naming the field) for unknown objects, objects off the table or
    intersecting each other, and a camera that does not see the table.
    """
    builder = builder or DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(plant_config or scenario.plant_config, builder)
    r2 = add_r2(plant, scenario.r2)
    top_z = table_top_height(scenario)
    add_table(plant, scenario.table, top_z)
    add_room(plant, scenario.room, scenario.table)

    specs = load_object_set(scenario.object_set) if scenario.objects else {}
    scene = Scene(scenario, builder, plant, scene_graph, r2, top_z)
    for i, placed in enumerate(scenario.objects):
        where = f"objects[{i}] '{placed.name}'"
        if placed.name not in specs:
            raise SceneError(
                f"{where}: no object of that name in object set '{scenario.object_set}' "
                f"(it has: {', '.join(sorted(specs))})"
            )
        spec = specs[placed.name]
        instance = placed.instance_name or placed.name
        if instance in scene.object_bodies:
            raise SceneError(f"{where}: '{instance}' is placed twice; give instance_name")
        X_WO = object_pose_on_table(spec, placed, top_z, where)
        _check_on_table(instance, spec, X_WO, scenario.table)
        body = add_object(plant, spec, instance)
        if weld_objects:
            plant.WeldFrames(plant.world_frame(), body.body_frame(), X_WO)
        else:
            plant.SetDefaultFloatingBaseBodyPose(body, X_WO)
        scene.object_specs[instance] = spec
        scene.object_bodies[instance] = body
        scene.X_WO_initial[instance] = X_WO

    plant.Finalize()
    set_default_r2_positions(plant, r2, scenario.r2)
    exclude_robot_self_collisions(plant, scene_graph, r2)
    add_renderer(scene_graph, scenario)
    check_objects_do_not_intersect(scene)
    check_camera_sees_table(scene)
    return scene


def check_objects_do_not_intersect(scene: Scene, tolerance: float = 1e-4) -> None:
    """Raises ``SceneError`` naming two objects whose initial poses interpenetrate."""
    if len(scene.object_bodies) < 2:
        return
    names = list(scene.object_bodies)
    specs = scene.object_specs
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            if boxes_overlap(
                specs[names[a]],
                scene.X_WO_initial[names[a]],
                specs[names[b]],
                scene.X_WO_initial[names[b]],
                tolerance,
            ):
                raise SceneError(
                    f"objects '{names[a]}' and '{names[b]}' intersect at their initial "
                    "poses; move one of them (xy) or turn it (yaw_deg)"
                )


def boxes_overlap(
    sa: ObjectSpec, Xa: RigidTransform, sb: ObjectSpec, Xb: RigidTransform, tol: float
) -> bool:
    """Exact overlap of two resting objects' shapes in the table plane.

    Objects rest on the table, so they intersect iff their footprints (convex polygons:
    rectangles for boxes, discs for cylinders and spheres, discretised) overlap.
    """
    pa, pb = _footprint_polygon(sa, Xa), _footprint_polygon(sb, Xb)
    # Separating axis test on both polygons' edge normals.
    for poly in (pa, pb):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
        for n in normals:
            n = n / (np.linalg.norm(n) + 1e-12)
            a, b = pa @ n, pb @ n
            if a.max() < b.min() + tol or b.max() < a.min() + tol:
                return False
    return True


def _footprint_polygon(spec: ObjectSpec, X_WO: RigidTransform) -> np.ndarray:
    if spec.shape in ("cylinder", "sphere", "ellipsoid") and np.allclose(
        X_WO.rotation().matrix()[:, 2], [0, 0, 1], atol=1e-6
    ):
        h = spec.half_extents()
        t = np.linspace(0, 2 * np.pi, 32, endpoint=False)
        ring = np.stack([h[0] * np.cos(t), h[1] * np.sin(t), np.zeros_like(t)], axis=1)
        return X_WO.multiply(ring.T).T[:, :2]
    xy = footprint_corners(spec, X_WO)
    return convex_hull(xy)


__all__ = [
    "Scene",
    "add_table",
    "build_scene",
    "camera_pose_in_world",
    "object_pose_on_table",
    "table_top_height",
]
