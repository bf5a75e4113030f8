# Generated novel objects for testing only (seed 9137): never used to choose
# anything. Written by drake_hiergrasp.scene.generated.write_object_set; do not edit
# by hand (tests/test_scene.py checks it against a fresh draw).
objects:
- name: gen_cylinder_00
  shape: cylinder
  size: [0.073, 0.175]
  mass: 0.386
  friction: 0.89
  texture:
    seed: 734999853
    colors:
    - [0.77, 0.23, 0.6]
    - [0.9, 0.94, 0.63]
    - [0.65, 0.11, 0.59]
    text: Milo
    style: labels
  category: ''
- name: gen_cylinder_01
  shape: cylinder
  size: [0.068, 0.107]
  mass: 0.125
  friction: 0.84
  texture:
    seed: 1555644108
    colors:
    - [0.69, 0.71, 0.31]
    - [0.4, 0.59, 0.25]
    - [0.79, 0.69, 0.48]
    text: Zomi
    style: labels
  category: ''
- name: gen_cylinder_02
  shape: cylinder
  size: [0.076, 0.106]
  mass: 0.129
  friction: 0.87
  texture:
    seed: 26735294
    colors:
    - [0.35, 0.37, 0.57]
    - [0.72, 0.81, 0.52]
    - [0.4, 0.38, 0.58]
    text: Sami
    style: labels
  category: ''
- name: gen_cylinder_03
  shape: cylinder
  size: [0.099, 0.175]
  mass: 0.45
  friction: 0.85
  texture:
    seed: 3752811
    colors:
    - [0.66, 0.26, 0.94]
    - [0.84, 0.13, 0.15]
    - [0.66, 0.48, 0.94]
    text: Praqui
    style: labels
  category: ''
- name: gen_cylinder_04
  shape: cylinder
  size: [0.096, 0.177]
  mass: 0.438
  friction: 0.87
  texture:
    seed: 2021910198
    colors:
    - [0.75, 0.67, 0.09]
    - [0.85, 0.55, 0.3]
    - [0.17, 0.8, 0.18]
    text: Katudor
    style: labels
  category: ''
- name: gen_cylinder_05
  shape: cylinder
  size: [0.066, 0.167]
  mass: 0.341
  friction: 0.86
  texture:
    seed: 1446476123
    colors:
    - [0.05, 0.43, 0.59]
    - [0.27, 0.69, 0.41]
    - [0.45, 0.51, 0.5]
    text: Saqui
    style: labels
  category: ''
- name: gen_cylinder_06
  shape: cylinder
  size: [0.07, 0.167]
  mass: 0.214
  friction: 0.87
  texture:
    seed: 296942930
    colors:
    - [0.23, 0.11, 0.23]
    - [0.84, 0.4, 0.42]
    - [0.2, 0.05, 0.24]
    text: Mimi
    style: labels
  category: ''
- name: gen_cylinder_07
  shape: cylinder
  size: [0.064, 0.111]
  mass: 0.165
  friction: 0.88
  texture:
    seed: 36417098
    colors:
    - [0.14, 0.57, 0.93]
    - [0.57, 0.23, 0.72]
    - [0.45, 0.3, 0.2]
    text: Kapra
    style: labels
  category: ''
- name: gen_cylinder_08
  shape: cylinder
  size: [0.085, 0.147]
  mass: 0.253
  friction: 0.82
  texture:
    seed: 1804795294
    colors:
    - [0.6, 0.3, 0.81]
    - [0.61, 0.14, 0.62]
    - [0.31, 0.27, 0.72]
    text: Vexnel
    style: labels
  category: ''
- name: gen_cylinder_09
  shape: cylinder
  size: [0.087, 0.126]
  mass: 0.208
  friction: 0.89
  texture:
    seed: 844003145
    colors:
    - [0.1, 0.12, 0.09]
    - [0.11, 0.31, 0.44]
    - [0.21, 0.84, 0.28]
    text: Dortu
    style: labels
  category: ''
- name: gen_cuboid_00
  shape: cuboid
  size: [0.051, 0.072, 0.124]
  mass: 0.209
  friction: 0.84
  texture:
    seed: 574988683
    colors:
    - [0.07, 0.47, 0.19]
    - [0.28, 0.72, 0.81]
    - [0.88, 0.27, 0.41]
    text: Midor
    style: labels
  category: ''
- name: gen_cuboid_01
  shape: cuboid
  size: [0.05, 0.077, 0.137]
  mass: 0.216
  friction: 0.83
  texture:
    seed: 984553694
    colors:
    - [0.94, 0.8, 0.67]
    - [0.9, 0.32, 0.81]
    - [0.91, 0.76, 0.72]
    text: Mizomi
    style: labels
  category: ''
- name: gen_cuboid_02
  shape: cuboid
  size: [0.047, 0.075, 0.167]
  mass: 0.228
  friction: 0.87
  texture:
    seed: 819752015
    colors:
    - [0.47, 0.73, 0.88]
    - [0.95, 0.24, 0.56]
    - [0.45, 0.67, 0.9]
    text: Dorpra
    style: labels
  category: ''
- name: gen_cuboid_03
  shape: cuboid
  size: [0.061, 0.161, 0.174]
  mass: 0.45
  friction: 0.87
  texture:
    seed: 2047103689
    colors:
    - [0.21, 0.38, 0.93]
    - [0.52, 0.22, 0.09]
    - [0.71, 0.07, 0.07]
    text: Vexquidor
    style: labels
  category: ''
- name: gen_cuboid_04
  shape: cuboid
  size: [0.047, 0.148, 0.147]
  mass: 0.45
  friction: 0.9
  texture:
    seed: 673076150
    colors:
    - [0.38, 0.78, 0.29]
    - [0.66, 0.78, 0.54]
    - [0.45, 0.18, 0.6]
    text: Quinel
    style: labels
  category: ''
- name: gen_cuboid_05
  shape: cuboid
  size: [0.067, 0.161, 0.109]
  mass: 0.422
  friction: 0.87
  texture:
    seed: 1743692884
    colors:
    - [0.21, 0.3, 0.57]
    - [0.72, 0.77, 0.84]
    - [0.43, 0.21, 0.91]
    text: Prazonel
    style: labels
  category: ''
- name: gen_cuboid_06
  shape: cuboid
  size: [0.049, 0.117, 0.168]
  mass: 0.45
  friction: 0.8
  texture:
    seed: 2003243712
    colors:
    - [0.45, 0.88, 0.17]
    - [0.82, 0.07, 0.46]
    - [0.41, 0.16, 0.06]
    text: Nelpraka
    style: labels
  category: ''
- name: gen_cuboid_07
  shape: cuboid
  size: [0.055, 0.079, 0.088]
  mass: 0.141
  friction: 0.87
  texture:
    seed: 1376836761
    colors:
    - [0.27, 0.75, 0.81]
    - [0.41, 0.82, 0.77]
    - [0.35, 0.12, 0.92]
    text: Salozo
    style: labels
  category: ''
- name: gen_cuboid_08
  shape: cuboid
  size: [0.062, 0.085, 0.1]
  mass: 0.17
  friction: 0.82
  texture:
    seed: 257411757
    colors:
    - [0.5, 0.76, 0.71]
    - [0.22, 0.58, 0.35]
    - [0.88, 0.12, 0.28]
    text: Tuquiqui
    style: labels
  category: ''
- name: gen_cuboid_09
  shape: cuboid
  size: [0.062, 0.122, 0.174]
  mass: 0.45
  friction: 0.87
  texture:
    seed: 1377246524
    colors:
    - [0.84, 0.19, 0.08]
    - [0.31, 0.28, 0.82]
    - [0.89, 0.36, 0.41]
    text: Kazomi
    style: labels
  category: ''
