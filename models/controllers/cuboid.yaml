# The sequenced controller's defaults for cuboids (drake_hiergrasp.control.config,
# ControllerConfig; fields left out keep the dataclass defaults). Pinched between thumb and
# index: the hand carries its pre-shape with the tips 5 cm outside their targets, and the
# ring and little fingers, which the pinch does not use, curled out of the way.
preshape:
  opening: 0.05
  tucked:
    left_ring_joint0: 1.9
    left_little_joint0: 1.9
arm:
  # A stalled arm within 3 cm of its target hands over to the hand phase, or further off
  # when the hand phase, rehearsed from there, brings the tips within 1 cm of their targets.
  stall_tolerance: 0.03
  stall_reach: 0.01
