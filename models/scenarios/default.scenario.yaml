# The built-in default scene: R2 at the table, its head camera 70 cm above the table top and
# looking down 55 deg (paper Section V), one cuboid in the left hand's working area.
# Schema: drake_hiergrasp/scene/scenario.py (Scenario). Units: m, deg.
object_set: training
objects:
  - name: redtea_box
    xy: [0.60, 0.20]
    yaw_deg: 10.0
