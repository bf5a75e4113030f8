# Novel objects for the robot trials (paper Table III); never used in training.
# Same schema and units as training.yaml.
objects:
  - {name: tumbler, shape: cylinder, size: [0.08, 0.14], mass: 0.25, friction: 0.8,
     texture: {seed: 21, colors: [[0.85, 0.88, 0.90], [0.20, 0.60, 0.55], [0.10, 0.10, 0.10]], text: Tumbler}}
  - {name: wipe_package, shape: cylinder, size: [0.085, 0.16], mass: 0.30, friction: 0.9,
     texture: {seed: 22, colors: [[0.30, 0.70, 0.35], [0.95, 0.95, 0.95], [0.05, 0.30, 0.10]], text: Wipes}}
  - {name: basil_container, shape: cylinder, size: [0.065, 0.11], mass: 0.15, friction: 0.9,
     texture: {seed: 23, colors: [[0.20, 0.45, 0.15], [0.95, 0.85, 0.30], [0.95, 0.95, 0.95]], text: Basil}}
  - {name: hemp_protein, shape: cylinder, size: [0.095, 0.15], mass: 0.40, friction: 0.9,
     texture: {seed: 24, colors: [[0.25, 0.25, 0.20], [0.55, 0.75, 0.25], [0.95, 0.95, 0.90]], text: Hemp}}
  - {name: duster, shape: cylinder, size: [0.06, 0.18], mass: 0.20, friction: 0.9,
     texture: {seed: 25, colors: [[0.90, 0.40, 0.60], [0.30, 0.20, 0.50], [0.98, 0.98, 0.98]], text: Swiffer}}
  - {name: cracker_box, shape: cuboid, size: [0.06, 0.15, 0.20], mass: 0.40, friction: 0.9,
     texture: {seed: 26, colors: [[0.85, 0.15, 0.10], [0.95, 0.85, 0.20], [0.10, 0.20, 0.60]], text: Cheez}}
  - {name: ritz_box, shape: cuboid, size: [0.055, 0.17, 0.10], mass: 0.30, friction: 0.9,
     texture: {seed: 27, colors: [[0.80, 0.10, 0.10], [0.95, 0.80, 0.25], [0.15, 0.25, 0.65]], text: Ritz}}
  - {name: bevita_box, shape: cuboid, size: [0.05, 0.13, 0.16], mass: 0.25, friction: 0.9,
     texture: {seed: 28, colors: [[0.95, 0.90, 0.70], [0.35, 0.20, 0.10], [0.80, 0.55, 0.10]], text: Belvita}}
  - {name: bag_box, shape: cuboid, size: [0.065, 0.12, 0.14], mass: 0.20, friction: 0.9,
     texture: {seed: 29, colors: [[0.20, 0.50, 0.80], [0.95, 0.95, 0.95], [0.90, 0.60, 0.10]], text: Ziploc}}
  - {name: energy_bar_box, shape: cuboid, size: [0.055, 0.14, 0.09], mass: 0.25, friction: 0.9,
     texture: {seed: 30, colors: [[0.10, 0.10, 0.10], [0.95, 0.50, 0.10], [0.95, 0.95, 0.95]], text: Energy}}
