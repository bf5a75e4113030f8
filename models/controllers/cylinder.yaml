# The sequenced controller's defaults for cylinders (drake_hiergrasp.control.config,
# ControllerConfig; fields left out keep the dataclass defaults). Enveloped: the hand comes
# in half open with the thumb and index tips 3 cm outside their targets, and the hand phase
# closes it onto the pre-shape; the close squeezes harder than the dataclass default.
preshape:
  approach_flexion: 0.5
  opening: 0.03
arm:
  # A stalled arm within 3 cm of its target hands over to the hand phase, or further off
  # when the hand phase, rehearsed from there, brings the tips within 1 cm of their targets.
  stall_tolerance: 0.03
  stall_reach: 0.01
close:
  # A firmer close: on the development poses (seeds 2017 and 4242, cylinders, hier-feat)
  # the default (0.5 rad, 3 cm) lifted 34 of 40; this 38 of 40 (4 slips fewer of 5, fingers
  # that squeeze harder); 1.0 rad and 5 cm also 38; a slower close and lift, or a more open
  # approach, 34.
  delta: 0.8
  squeeze: 0.04
