# Training objects of the R2 grasping dataset (paper Section V): 6 cylinders and 6 cuboids
# with household sizes R2's left hand can close on. Schema: drake_hiergrasp/scene/objects.py.
# Sizes in metres: cylinder [diameter, height]; cuboid [depth x (front to back, the span the
# thumb and index close across), width y, height z]. Masses in kg.
objects:
  - {name: cetaphil_jar, shape: cylinder, size: [0.085, 0.095], mass: 0.30, friction: 0.9,
     texture: {seed: 1, colors: [[0.95, 0.95, 0.97], [0.10, 0.35, 0.70], [0.05, 0.15, 0.40]], text: Cetaphil}}
  - {name: wood_cylinder, shape: cylinder, size: [0.065, 0.15], mass: 0.25, friction: 0.9,
     texture: {seed: 2, colors: [[0.76, 0.58, 0.38], [0.55, 0.38, 0.22], [0.35, 0.22, 0.12]], text: Wood}}
  - {name: maxwell_can, shape: cylinder, size: [0.10, 0.13], mass: 0.40, friction: 0.8,
     texture: {seed: 3, colors: [[0.10, 0.20, 0.55], [0.85, 0.75, 0.30], [0.95, 0.95, 0.95]], text: Maxwell}}
  - {name: blue_jar, shape: cylinder, size: [0.075, 0.10], mass: 0.25, friction: 0.9,
     texture: {seed: 4, colors: [[0.15, 0.40, 0.85], [0.95, 0.95, 0.95], [0.05, 0.10, 0.30]], text: Nivea}}
  - {name: paper_roll, shape: cylinder, size: [0.105, 0.11], mass: 0.12, friction: 1.0,
     texture: {seed: 5, colors: [[0.97, 0.97, 0.95], [0.70, 0.85, 0.95], [0.40, 0.55, 0.75]], text: Soft}}
  - {name: yellow_jar, shape: cylinder, size: [0.07, 0.12], mass: 0.22, friction: 0.9,
     texture: {seed: 6, colors: [[0.95, 0.80, 0.15], [0.80, 0.20, 0.10], [0.20, 0.15, 0.05]], text: Honey}}
  - {name: cube_box, shape: cuboid, size: [0.07, 0.07, 0.07], mass: 0.15, friction: 0.9,
     texture: {seed: 7, colors: [[0.90, 0.30, 0.20], [0.98, 0.95, 0.85], [0.20, 0.10, 0.10]], text: Cube}}
  - {name: redtea_box, shape: cuboid, size: [0.065, 0.135, 0.08], mass: 0.15, friction: 0.9,
     texture: {seed: 8, colors: [[0.70, 0.08, 0.10], [0.95, 0.85, 0.55], [0.20, 0.05, 0.05]], text: Red Tea}}
  - {name: bandage_box, shape: cuboid, size: [0.045, 0.095, 0.13], mass: 0.10, friction: 0.9,
     texture: {seed: 9, colors: [[0.95, 0.95, 0.95], [0.10, 0.45, 0.80], [0.85, 0.10, 0.10]], text: Band}}
  - {name: twinings_box, shape: cuboid, size: [0.07, 0.14, 0.075], mass: 0.12, friction: 0.9,
     texture: {seed: 10, colors: [[0.10, 0.10, 0.12], [0.85, 0.70, 0.30], [0.95, 0.95, 0.90]], text: Twinings}}
  - {name: brillo_box, shape: cuboid, size: [0.06, 0.11, 0.10], mass: 0.20, friction: 0.9,
     texture: {seed: 11, colors: [[0.95, 0.95, 0.92], [0.85, 0.10, 0.10], [0.10, 0.35, 0.75]], text: Brillo}}
  - {name: tazo_box, shape: cuboid, size: [0.07, 0.125, 0.075], mass: 0.12, friction: 0.9,
     texture: {seed: 12, colors: [[0.55, 0.20, 0.45], [0.95, 0.90, 0.80], [0.15, 0.05, 0.15]], text: Tazo}}
