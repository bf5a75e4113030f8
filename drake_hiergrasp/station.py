"""The grasp station: R2, its table and objects, the head camera and gravity feed-forward as one
Diagram with named ports (paper Section V's simulated set-up).

``make_grasp_station(scenario)`` reads like the scene: plant and scene graph with R2, the
table and the objects (``build_scene``), the head camera (Drake's ``RgbdSensor``) and its
intrinsics, R2's gravity feed-forward, optionally meshcat; then it exports the ports a
controller or a perception pipeline is wired to, by name only (manipulation's
``MakeHardwareStation``, Drake's ``hardware_sim``)::

    inputs:   r2.desired_state
    outputs:  head_camera.color_image  head_camera.depth_image_32f  head_camera.label_image
              head_camera.camera_pose  head_camera.camera_info
              r2.state  body_poses  contact_results  query_object

(``head_camera`` is ``scenario.camera.name``.) Nothing outside the station connects to the
plant or the sensor directly; the station's ``plant`` and ``scene`` are there to build
controllers (kinematics on R2's joints) and to read what the trial log records.
"""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat, SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource

from drake_hiergrasp.control.position import add_gravity_compensation
from drake_hiergrasp.scene.build import Scene, build_scene
from drake_hiergrasp.scene.scenario import Scenario
from drake_hiergrasp.sensing.rgbd import add_rgbd_sensor
from drake_hiergrasp.visualization import add_meshcat

CAMERA_PORTS = ("color_image", "depth_image_32f", "label_image", "camera_pose", "camera_info")
"""The head camera's output ports, each exported as ``{camera}.{port}``."""


class GraspStation(Diagram):
    """The simulated R2 work cell as one Diagram (see the module docstring for its ports).

    Besides the ports: ``scene`` (the built scene's handles: plant, scene graph, R2's model
    instance, the objects' bodies and initial poses, the table height), ``camera`` (the
    head camera's name, the prefix of its ports) and ``meshcat`` (or None).
    """

    def __init__(self, scenario: Scenario, meshcat: Meshcat | None = None):
        super().__init__()
        builder = DiagramBuilder()
        scene = build_scene(scenario, builder)
        plant, scene_graph = scene.plant, scene.scene_graph
        camera = add_rgbd_sensor(builder, scene)
        info = builder.AddSystem(
            ConstantValueSource(
                AbstractValue.Make(camera.default_color_render_camera().core().intrinsics())
            )
        )
        info.set_name("camera_info")
        add_gravity_compensation(builder, scene)
        if meshcat is not None:
            add_meshcat(builder, scene, meshcat)

        cam = scenario.camera.name
        r2 = plant.GetModelInstanceName(scene.r2.model)
        camera_outputs = {
            "color_image": camera.color_image_output_port(),
            "depth_image_32f": camera.depth_image_32F_output_port(),
            "label_image": camera.label_image_output_port(),
            "camera_pose": camera.body_pose_in_world_output_port(),
            "camera_info": info.get_output_port(),
        }
        for name in CAMERA_PORTS:
            builder.ExportOutput(camera_outputs[name], f"{cam}.{name}")
        builder.ExportInput(
            plant.get_desired_state_input_port(scene.r2.model), f"{r2}.desired_state"
        )
        builder.ExportOutput(plant.get_state_output_port(scene.r2.model), f"{r2}.state")
        builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
        builder.ExportOutput(plant.get_contact_results_output_port(), "contact_results")
        builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
        builder.BuildInto(self)
        self.set_name("grasp_station")
        self.scene = scene
        self.camera = cam
        self.robot = r2
        self.meshcat = meshcat

    @property
    def plant(self) -> MultibodyPlant:
        """The station's MultibodyPlant (for kinematics; wire to the ports, not to it)."""
        return self.scene.plant

    @property
    def scene_graph(self) -> SceneGraph:
        """The station's SceneGraph."""
        return self.scene.scene_graph

    def camera_port(self, name: str) -> str:
        """The exported name of the head camera's port ``name`` (one of ``CAMERA_PORTS``)."""
        if name not in CAMERA_PORTS:
            raise KeyError(f"the head camera has no port '{name}' (it has: {CAMERA_PORTS})")
        return f"{self.camera}.{name}"


def make_grasp_station(scenario: Scenario, meshcat: Meshcat | None = None) -> GraspStation:
    """The station of ``scenario``: plant and scene graph with R2, the table and the objects,
    the head camera, gravity feed-forward and (with ``meshcat``) a meshcat visualizer, built
    as one Diagram with named ports.

    Raises ``SceneError`` (naming the field) for a scenario that cannot be built
    (``drake_hiergrasp.scene.build.build_scene``)."""
    return GraspStation(scenario, meshcat)


def port_names(system) -> dict[str, list[str]]:
    """``{"inputs": [...], "outputs": [...]}``: the names of a system's ports."""
    return {
        "inputs": [system.get_input_port(i).get_name() for i in range(system.num_input_ports())],
        "outputs": [system.get_output_port(i).get_name() for i in range(system.num_output_ports())],
    }


def connect_by_name(builder: DiagramBuilder, source, sink, names=None) -> None:
    """Connects each input port of ``sink`` (or only ``names``) to the output port of the
    same name of ``source``: how generators and controllers are wired to the station.

    Raises ``KeyError`` naming the port ``source`` lacks and the ports it has."""
    names = port_names(sink)["inputs"] if names is None else list(names)
    have = port_names(source)["outputs"]
    for name in names:
        if name not in have:
            raise KeyError(
                f"'{sink.get_name()}' needs the input '{name}', which '{source.get_name()}' "
                f"does not output (it outputs: {', '.join(have)})"
            )
        builder.Connect(source.GetOutputPort(name), sink.GetInputPort(name))


__all__ = [
    "CAMERA_PORTS",
    "GraspStation",
    "Scene",
    "connect_by_name",
    "make_grasp_station",
    "port_names",
]
