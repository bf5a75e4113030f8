# A cylinder and a cuboid side by side, with warmer light.
object_set: training
objects:
  - {name: maxwell_can, xy: [0.62, 0.28]}
  - {name: tazo_box, xy: [0.58, 0.12], yaw_deg: -20.0}
lights:
  - {type: directional, color: {rgba: [1.0, 0.92, 0.80, 1.0]}, intensity: 0.9, direction: [0, 0, 1], frame: camera}
  - {type: directional, color: {rgba: [1.0, 0.95, 0.85, 1.0]}, intensity: 0.6, direction: [0.2, 0.3, -1.0], frame: world}
