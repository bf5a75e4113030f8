"""Write our Robonaut-2 model, ``models/r2/r2_left_arm_hand.urdf``.

Usage (from the repository root)::

    python tools/write_r2_urdf.py            # rewrite the URDF
    python tools/write_r2_urdf.py --check    # exit 1 if the committed file is stale

The kinematics (joint origins, axes and limits) are the figures of NASA's public R2
description as listed in ``shared/reference/r2_left_arm_hand_kinematics.md`` (variant A).
Everything else is ours: primitive collision and visual geometry sized to the real links,
masses chosen for a well-behaved contact simulation (``PHALANX_MASS`` per phalanx),
inertias computed from the primitives, hydroelastic contact properties on the hand and PD
actuators.

Frames: world z is up; the robot stands at the world origin, faces world +x, and its left
is world +y. Every revolute joint turns about its own +z, as in the R2 files.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "models" / "r2" / "r2_left_arm_hand.urdf"

PI = math.pi

# Materials (R2: white arm shells, gold helmet, dark hand).
WHITE = "0.92 0.92 0.90 1"
GREY = "0.55 0.56 0.58 1"
DARK = "0.20 0.20 0.22 1"
GOLD = "0.85 0.65 0.20 1"
BLACK = "0.05 0.05 0.05 1"

# Contact properties: compliant fingers, tuned on simulated multi-finger grasps.
HAND_CONTACT = {
    "hydroelastic_modulus": 1.0e6,
    "mesh_resolution_hint": 0.005,
    "mu": 1.0,
    "point_contact_stiffness": 3.0e4,
    "hunt_crossley_dissipation": 5.0,
}
ARM_CONTACT = {"mu": 0.6, "point_contact_stiffness": 3.0e4}


@dataclass
class Shape:
    """A primitive with its pose in the link frame."""

    kind: str  # "capsule", "cylinder", "box", "sphere"
    size: tuple[float, ...]  # capsule/cylinder (r, L); box (x, y, z); sphere (r,)
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    color: str = WHITE
    collide: bool = True
    visual: bool = True

    def geometry_xml(self) -> str:
        if self.kind in ("capsule", "cylinder"):
            r, length = self.size
            return f'<{self.kind} radius="{r:.6g}" length="{length:.6g}"/>'
        if self.kind == "box":
            return '<box size="{:.6g} {:.6g} {:.6g}"/>'.format(*self.size)
        if self.kind == "sphere":
            return f'<sphere radius="{self.size[0]:.6g}"/>'
        raise ValueError(self.kind)

    def unit_inertia_about_center(self) -> tuple[float, float, float]:
        """Principal unit inertia (per kg) in the shape's own frame."""
        if self.kind in ("capsule", "cylinder"):
            r, length = self.size
            if self.kind == "capsule":
                length = length + 4.0 / 3.0 * r  # a cylinder of equal volume, roughly
            ixx = (3 * r * r + length * length) / 12.0
            return (ixx, ixx, r * r / 2.0)
        if self.kind == "box":
            x, y, z = self.size
            return ((y * y + z * z) / 12, (x * x + z * z) / 12, (x * x + y * y) / 12)
        r = self.size[0]
        return (0.4 * r * r,) * 3


@dataclass
class Link:
    """A URDF link: mass, the shape whose inertia it takes, and its shapes."""

    name: str
    mass: float = 0.0
    shapes: list[Shape] = field(default_factory=list)
    contact: dict | None = None

    def xml(self) -> str:
        lines = [f"  <link name={quoteattr(self.name)}>"]
        if self.mass > 0:
            # Inertia of the first shape, scaled to the mass, about that shape's centre.
            s = self.shapes[0] if self.shapes else Shape("sphere", (0.02,))
            ixx, iyy, izz = (self.mass * v for v in s.unit_inertia_about_center())
            lines.append(
                "    <inertial>"
                f'<origin xyz="{_v(s.xyz)}" rpy="{_v(s.rpy)}"/>'
                f'<mass value="{self.mass:.6g}"/>'
                f'<inertia ixx="{ixx:.6g}" iyy="{iyy:.6g}" izz="{izz:.6g}"'
                ' ixy="0" ixz="0" iyz="0"/></inertial>'
            )
        for i, s in enumerate(self.shapes):
            origin = f'<origin xyz="{_v(s.xyz)}" rpy="{_v(s.rpy)}"/>'
            if s.visual:
                lines.append(
                    f'    <visual name="{self.name}_visual{i}">{origin}'
                    f"<geometry>{s.geometry_xml()}</geometry>"
                    f'<material><color rgba="{s.color}"/></material></visual>'
                )
            if s.collide:
                lines.append(
                    f'    <collision name="{self.name}_collision{i}">{origin}'
                    f"<geometry>{s.geometry_xml()}</geometry>"
                    f"{_proximity(self.contact)}</collision>"
                )
        lines.append("  </link>")
        return "\n".join(lines)


@dataclass
class Joint:
    """A URDF joint; revolute joints turn about +z."""

    name: str
    kind: str  # "revolute" or "fixed"
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    lower: float = 0.0
    upper: float = 0.0
    effort: float = 0.0
    mimic: str | None = None
    damping: float = 0.0

    def xml(self) -> str:
        s = (
            f"  <joint name={quoteattr(self.name)} type={quoteattr(self.kind)}>"
            f'<parent link="{self.parent}"/><child link="{self.child}"/>'
            f'<origin xyz="{_v(self.xyz)}" rpy="{_v(self.rpy)}"/>'
        )
        if self.kind == "revolute":
            s += '<axis xyz="0 0 1"/>'
            s += (
                f'<limit lower="{self.lower:.6g}" upper="{self.upper:.6g}"'
                f' effort="{self.effort:.6g}" velocity="10"/>'
            )
            if self.damping:
                s += f'<dynamics damping="{self.damping:.6g}"/>'
            if self.mimic:
                s += f'<mimic joint="{self.mimic}" multiplier="1" offset="0"/>'
        return s + "</joint>"


def _v(t) -> str:
    return " ".join(f"{x:.10g}" for x in t)


def _proximity(c: dict | None) -> str:
    if not c:
        return ""
    p = "<drake:proximity_properties>"
    if "hydroelastic_modulus" in c:
        p += "<drake:compliant_hydroelastic/>"
        p += f'<drake:hydroelastic_modulus value="{c["hydroelastic_modulus"]:.6g}"/>'
        p += f'<drake:mesh_resolution_hint value="{c["mesh_resolution_hint"]:.6g}"/>'
    if "hunt_crossley_dissipation" in c:
        p += f'<drake:hunt_crossley_dissipation value="{c["hunt_crossley_dissipation"]:.6g}"/>'
    p += f'<drake:point_contact_stiffness value="{c["point_contact_stiffness"]:.6g}"/>'
    p += f'<drake:mu_dynamic value="{c["mu"]:.6g}"/><drake:mu_static value="{c["mu"]:.6g}"/>'
    return p + "</drake:proximity_properties>"


def _segment_x(length: float, r: float, color: str = DARK, to_tip: bool = False) -> Shape:
    """A capsule along the link's +x from the joint to the next joint (or fingertip).

    For a distal phalanx (``to_tip``) the capsule's round end reaches exactly the tip point,
    so the named tip frame lies on the finger's surface.
    """
    if to_tip:
        a, b = 0.0, length - r
    else:
        a, b = 0.0, length
    return Shape("capsule", (r, b - a), ((a + b) / 2, 0, 0), (0, PI / 2, 0), color)


def _segment_z(z0: float, z1: float, r: float, x: float = 0.0, color: str = WHITE) -> Shape:
    return Shape("capsule", (r, z1 - z0), (x, 0, (z0 + z1) / 2), (0, 0, 0), color)


# Actuator gains: (kp [Nm/rad], kd [Nms/rad], effort limit [Nm]). The arm is PD plus the
# gravity feed-forward our diagram adds; the fingers' gains were tuned on simulated grasps.
ARM_GAINS = [
    (800.0, 80.0, 300.0),
    (800.0, 80.0, 300.0),
    (400.0, 40.0, 200.0),
    (400.0, 40.0, 200.0),
    (100.0, 10.0, 60.0),
    (40.0, 4.0, 30.0),
    (40.0, 4.0, 30.0),
]
FINGER_GAINS = (1.0, 0.02, 2.0)
PHALANX_MASS = 0.02  # kg
ROTOR_INERTIA = 1e-4  # kg m^2, helps any explicit controller


def build() -> tuple[list[Link], list[Joint], list[tuple[str, tuple]]]:
    """Links, joints and actuators of the model."""
    links: list[Link] = []
    joints: list[Joint] = []
    actuators: list[tuple[str, tuple]] = []

    def link(name, mass=0.0, shapes=(), contact=None):
        links.append(Link(name, mass, list(shapes), contact))

    def fixed(name, parent, child, xyz, rpy):
        joints.append(Joint(name, "fixed", parent, child, xyz, rpy))

    def revolute(name, parent, child, xyz, rpy, lower, upper, gains=None, mimic=None):
        joints.append(
            Joint(
                name,
                "revolute",
                parent,
                child,
                xyz,
                rpy,
                lower,
                upper,
                effort=(gains[2] if gains else 1.0),
                mimic=mimic,
            )
        )
        if gains:
            actuators.append((name, gains))

    # --- Stand and torso (world z up). R2 "variant A" stands 0.72 m on a stanchion. -----
    link(
        "r2_stand",
        50.0,
        [
            Shape("cylinder", (0.07, 0.70), (0, 0, 0.35), color=GREY, collide=False),
            Shape("box", (0.40, 0.40, 0.02), (0, 0, 0.01), color=GREY, collide=False),
            Shape("box", (0.26, 0.46, 0.40), (-0.07, 0, 1.15), color=WHITE, collide=False),
            Shape("box", (0.22, 0.36, 0.24), (-0.07, 0, 0.86), color=GREY, collide=False),
            # A visual-only right shoulder and upper arm, so the robot reads as R2.
            Shape("sphere", (0.075,), (-0.065, -0.31, 1.265), color=WHITE, collide=False),
            Shape("capsule", (0.055, 0.30), (-0.065, -0.33, 1.05), color=WHITE, collide=False),
        ],
    )
    fixed("r2_stand_weld", "world", "r2_stand", (0, 0, 0), (0, 0, 0))
    # robot_base: z down, x forward (R2 convention), 0.72 m above the floor.
    link("r2_robot_base")
    fixed("r2_robot_base_joint", "r2_stand", "r2_robot_base", (0, 0, 0.72), (PI, 0, 0))
    # The waist joint is fixed at zero; chest_base is the left shoulder's root.
    link("r2_waist_center")
    fixed("r2_waist_joint", "r2_robot_base", "r2_waist_center", (0, 0, 0), (0, 0, 0))
    link("r2_chest_base")
    fixed(
        "r2_chest_base_joint",
        "r2_waist_center",
        "r2_chest_base",
        (-0.01235 - 0.05299202, 0, -0.5442458),
        (0, 0, 0),
    )

    # --- Neck and head: revolute in the file; our loader welds them at a chosen pose. ----
    link("r2_neck_base", 0.1, [Shape("sphere", (0.03,), color=GREY, collide=False)])
    revolute(
        "r2_neck_joint0",
        "r2_waist_center",
        "r2_neck_base",
        (0.08636, 0, -0.6142228),
        (-1.570796, 0, 0),
        -0.7,
        0.175,
    )
    link(
        "r2_neck_lower_pitch",
        0.1,
        [
            Shape("capsule", (0.03, 0.15), (0.0, 0, 0.09), color=GREY, collide=False),
        ],
    )
    revolute(
        "r2_neck_joint1",
        "r2_neck_base",
        "r2_neck_lower_pitch",
        (-0.0762, 0, 0),
        (-1.570796, 0, 0),
        -1.22,
        1.22,
    )
    link("r2_neck_roll", 0.1)
    revolute(
        "r2_neck_joint2",
        "r2_neck_lower_pitch",
        "r2_neck_roll",
        (0.0508, 0, 0.1777619),
        (1.570796, 0, 0),
        -0.7,
        0.175,
    )
    # The head shell (gold helmet, black visor) on neck_upper_pitch, x toward the face.
    link(
        "r2_head",
        0.1,
        [
            # Head frame: x forward, z down. The camera sits just in front of the visor.
            Shape("box", (0.18, 0.22, 0.24), (0.015, 0.0, -0.10), color=GOLD, collide=False),
            Shape("box", (0.01, 0.16, 0.07), (0.11, 0.0, -0.13), color=BLACK, collide=False),
        ],
    )
    fixed("r2_head_joint", "r2_neck_roll", "r2_head", (0, 0, 0), (1.570796, 0, 0))
    # The Asus Xtion frame. With R2's numbers it already has the optical convention (z =
    # viewing direction, x right, y down: forward and 4 deg down at neck zero, as the R2
    # files' camera plugin sees); the optical frame, where our RGB-D sensor sits, is named
    # separately so that a user can re-mount the sensor without touching the kinematics.
    link("asus_frame")
    fixed("asus_frame_joint", "r2_head", "asus_frame", (0.12, -0.015, -0.14), (1.50, 0, 1.57))
    link("asus_rgb_optical_frame")
    fixed(
        "asus_rgb_optical_frame_joint", "asus_frame", "asus_rgb_optical_frame", (0, 0, 0), (0, 0, 0)
    )

    # --- Left arm: 7 revolute joints (variant A origins and limits). --------------------
    arm = ARM_CONTACT
    link(
        "left_shoulder_roll",
        6.168856232,
        [_segment_z(0.05, 0.26, 0.07), Shape("sphere", (0.075,), (0, 0, 0.3), collide=False)],
    )
    revolute(
        "left_arm_joint0",
        "r2_chest_base",
        "left_shoulder_roll",
        (0, 0, 0),
        (-1.5664, 0, -2.8802),
        -1.57,
        1.57,
        ARM_GAINS[0],
    )
    link("left_shoulder_pitch", 4.4270615312, [Shape("sphere", (0.07,), color=GREY, collide=False)])
    revolute(
        "left_arm_joint1",
        "left_shoulder_roll",
        "left_shoulder_pitch",
        (0, 0, 0.316611),
        (-1.5701, 0, 1.570796),
        -1.66,
        0.175,
        ARM_GAINS[1],
    )
    link("left_upper_arm", 4.853438359, [_segment_z(0.06, 0.30, 0.06)], contact=arm)
    revolute(
        "left_arm_joint2",
        "left_shoulder_pitch",
        "left_upper_arm",
        (0, 0, 0),
        (1.57, 0, 0),
        -4.89,
        -0.79,
        ARM_GAINS[2],
    )
    link(
        "left_elbow",
        2.9710300235,
        [Shape("sphere", (0.06,), (0.027, 0, 0), color=GREY)],
        contact=arm,
    )
    revolute(
        "left_arm_joint3",
        "left_upper_arm",
        "left_elbow",
        (-0.05437886, 0, 0.3564382),
        (-1.5748, 0, 0),
        -2.79,
        -0.087,
        ARM_GAINS[3],
    )
    link("left_lower_arm", 6.939963261, [_segment_z(0.05, 0.30, 0.05)], contact=arm)
    revolute(
        "left_arm_joint4",
        "left_elbow",
        "left_lower_arm",
        (0.0540385, 0, 0),
        (1.5738, 0, 0),
        -1.3,
        4.45,
        ARM_GAINS[4],
    )
    link("left_wrist_pitch", 0.2, [Shape("sphere", (0.03,), color=GREY, collide=False)])
    revolute(
        "left_arm_joint5",
        "left_lower_arm",
        "left_wrist_pitch",
        (0, 0, 0.3570478),
        (-1.5952, 0, 0),
        -1.22,
        1.22,
        ARM_GAINS[5],
    )
    # wrist_yaw carries the palm: fingers extend along +x, flex toward +z, thumb on +y.
    hand = HAND_CONTACT
    link(
        "left_wrist_yaw",
        1.0,
        [
            Shape("box", (0.095, 0.092, 0.034), (0.0525, -0.006, -0.019), color=DARK),
            Shape(
                "cylinder", (0.035, 0.04), (-0.01, 0, -0.012), (0, PI / 2, 0), GREY, collide=False
            ),
        ],
        contact=hand,
    )
    revolute(
        "left_arm_joint6",
        "left_wrist_pitch",
        "left_wrist_yaw",
        (-0.00001156, -0.006072621, 0),
        (1.6505, 0, -1.5727),
        -0.785,
        0.785,
        ARM_GAINS[6],
    )
    # The hand frame H of the paper: R2's palm frame.
    link("left_palm")
    fixed("left_palm_joint", "left_wrist_yaw", "left_palm", (0, 0, 0), (0, 0, -0.014))

    # --- Left hand. -----------------------------------------------------------------------
    g = FINGER_GAINS
    m = PHALANX_MASS
    # Thumb: roll, proximal, medial, distal (4 actuated).
    link(
        "left_thumb_base",
        0.05,
        [Shape("sphere", (0.013,), (0.006, 0, 0), color=DARK)],
        contact=hand,
    )
    revolute(
        "left_thumb_joint0",
        "left_wrist_yaw",
        "left_thumb_base",
        (0.03302, 0.03048, 0.00635),
        (-1.57079632679, 0, 1.30899702752),
        -1.2217,
        0.0,
        g,
    )
    link("left_thumb_medial_prime", m, [_segment_x(0.030734, 0.011)], contact=hand)
    # joint1's origin folds in the fixed thumb_base → thumb_proximal transform.
    revolute(
        "left_thumb_joint1",
        "left_thumb_base",
        "left_thumb_medial_prime",
        (0.011938, 0, 0),
        (-1.570796, 0, 0),
        0.0,
        1.3963,
        g,
    )
    link("left_thumb_medial", m, [_segment_x(0.03937, 0.011)], contact=hand)
    revolute(
        "left_thumb_joint2",
        "left_thumb_medial_prime",
        "left_thumb_medial",
        (0.030734, -0.001905, 0.00254),
        (-0.698132284627, 0, 0),
        0.0,
        1.2217,
        g,
    )
    link("left_thumb_distal", m, [_segment_x(0.03302, 0.010, to_tip=True)], contact=hand)
    revolute(
        "left_thumb_joint3",
        "left_thumb_medial",
        "left_thumb_distal",
        (0.03937, 0, 0),
        (0, 0, 0),
        -0.5236,
        1.57,
        g,
    )
    link("left_thumb_tip")
    fixed("left_thumb_tip_joint", "left_thumb_distal", "left_thumb_tip", (0.03302, 0, 0), (0, 0, 0))

    # Index and middle: yaw, proximal, medial actuated; distal follows medial.
    for finger, base_xyz, base_yaw in (
        ("index", (0.0994646728, 0.0271119346, -0.0161544), 0.122172725275),
        ("middle", (0.10646537, 0.00254, -0.0161544), 0.0),
    ):
        f = f"left_{finger}"
        link(f"{f}_yaw", m, [Shape("sphere", (0.0105,), (0.004, 0, 0), color=DARK)], contact=hand)
        revolute(
            f"{f}_joint0",
            "left_wrist_yaw",
            f"{f}_yaw",
            base_xyz,
            (0, 0, base_yaw),
            -0.3491,
            0.3491,
            g,
        )
        link(f"{f}_proximal", m, [_segment_x(0.04445, 0.0105)], contact=hand)
        revolute(
            f"{f}_joint1",
            f"{f}_yaw",
            f"{f}_proximal",
            (0.009652, 0, 0),
            (1.570796, 0, 0),
            0.0,
            1.57,
            g,
        )
        link(f"{f}_medial", m, [_segment_x(0.03048, 0.010)], contact=hand)
        revolute(
            f"{f}_joint2", f"{f}_proximal", f"{f}_medial", (0.04445, 0, 0), (0, 0, 0), 0.0, 1.57, g
        )
        link(f"{f}_distal", m, [_segment_x(0.024638, 0.009, to_tip=True)], contact=hand)
        revolute(
            f"{f}_joint3",
            f"{f}_medial",
            f"{f}_distal",
            (0.03048, 0, 0),
            (0, 0, 0),
            0.0,
            1.57,
            mimic=f"{f}_joint2",
        )
        link(f"{f}_tip")
        fixed(f"{f}_tip_joint", f"{f}_distal", f"{f}_tip", (0.024638, 0, 0), (0, 0, 0))

    # Ring and little: one actuated joint each; medial and distal follow it.
    for finger, base_xyz, base_rpy in (
        ("ring", (0.1084570602, -0.0197673468, -0.012319), (1.57079632679, 0, -0.122172725275)),
        (
            "little",
            (0.094635701, -0.0403792436, -0.0060878212),
            (1.60570321374, -0.0872667473393, -0.17453258148),
        ),
    ):
        f = f"left_{finger}"
        link(f"{f}_proximal", m, [_segment_x(0.04445, 0.0095)], contact=hand)
        revolute(
            f"{f}_joint0", "left_wrist_yaw", f"{f}_proximal", base_xyz, base_rpy, 0.0, 2.9671, g
        )
        link(f"{f}_medial", m, [_segment_x(0.03048, 0.009)], contact=hand)
        revolute(
            f"{f}_joint1",
            f"{f}_proximal",
            f"{f}_medial",
            (0.04445, 0, 0),
            (0, 0, 0),
            0.0,
            2.9671,
            mimic=f"{f}_joint0",
        )
        link(f"{f}_distal", m, [_segment_x(0.024638, 0.0085, to_tip=True)], contact=hand)
        revolute(
            f"{f}_joint2",
            f"{f}_medial",
            f"{f}_distal",
            (0.03048, 0, 0),
            (0, 0, 0),
            0.0,
            2.9671,
            mimic=f"{f}_joint0",
        )
        link(f"{f}_tip")
        fixed(f"{f}_tip_joint", f"{f}_distal", f"{f}_tip", (0.024638, 0, 0), (0, 0, 0))

    return links, joints, actuators


def render() -> str:
    """The URDF text."""
    links, joints, actuators = build()
    out = [
        '<?xml version="1.0"?>',
        "<!-- Generated by tools/write_r2_urdf.py: edit that file, not this one. -->",
        "<!-- Robonaut-2 upper body on its stand with the left arm and hand (our model: -->",
        "<!-- kinematics from NASA's public R2 description, geometry and dynamics ours). -->",
        '<robot name="r2" xmlns:drake="http://drake.mit.edu">',
    ]
    out += [lk.xml() for lk in links]
    out += [j.xml() for j in joints]
    for name, (kp, kd, _effort) in actuators:
        out.append(
            "  <transmission><type>transmission_interface/SimpleTransmission</type>"
            f'<joint name="{name}"><hardwareInterface>PositionJointInterface'
            f'</hardwareInterface></joint><actuator name="{name}_actuator">'
            f'<drake:rotor_inertia value="{ROTOR_INERTIA:.6g}"/>'
            f'<drake:controller_gains p="{kp:.6g}" d="{kd:.6g}"/></actuator></transmission>'
        )
    out.append("</robot>")
    return "\n".join(out) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="fail if the file is stale")
    args = parser.parse_args()
    text = render()
    if args.check:
        if not OUT.exists() or OUT.read_text() != text:
            print(f"{OUT} is stale: run python tools/write_r2_urdf.py", file=sys.stderr)
            return 1
        return 0
    OUT.write_text(text)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
