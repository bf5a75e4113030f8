# The sequenced controller's defaults for cylinders (drake_hiergrasp.control.config,
# ControllerConfig; fields left out keep the dataclass defaults). Enveloped: the hand comes
# in half open with the thumb and index tips 3 cm outside their targets, and the hand phase
# closes it onto the pre-shape.
preshape:
  approach_flexion: 0.5
  opening: 0.03
arm:
  # A stalled arm within 3 cm of its target hands over to the hand phase.
  stall_tolerance: 0.03
