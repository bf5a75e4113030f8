# Clutter distractors: neither cylinders nor cuboids. Sizes are diameters (m).
objects:
  - {name: tennis_ball, shape: sphere, size: [0.065], mass: 0.058, friction: 0.9,
     texture: {colors: [[0.80, 0.90, 0.20]]}}
  - {name: orange, shape: sphere, size: [0.075], mass: 0.15, friction: 0.9,
     texture: {colors: [[0.95, 0.55, 0.10]]}}
  - {name: egg_toy, shape: ellipsoid, size: [0.05, 0.05, 0.07], mass: 0.06, friction: 0.9,
     texture: {colors: [[0.95, 0.90, 0.80]]}}
  - {name: soap_bar, shape: ellipsoid, size: [0.09, 0.06, 0.035], mass: 0.10, friction: 0.6,
     texture: {colors: [[0.60, 0.80, 0.95]]}}
  - {name: rubber_duck, shape: ellipsoid, size: [0.08, 0.06, 0.06], mass: 0.05, friction: 0.9,
     texture: {colors: [[0.98, 0.85, 0.10]]}}
  - {name: plum, shape: sphere, size: [0.05], mass: 0.06, friction: 0.9,
     texture: {colors: [[0.45, 0.10, 0.35]]}}
