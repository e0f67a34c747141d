name: complex-D
world: jackal
split: test
shape: polygon
control_points: [[-2.6, -1.6], [2.6, -1.6], [2.6, 0.2], [1.4, 0.2], [1.4, 1.6], [-0.2, 1.6], [-0.2, 0.4], [-1.3, 0.4], [-1.3, 1.6], [-2.6, 1.6]]
corner_radius: 0.3
lane_width: 0.76
surface: carpet_b
description: "Damaged variant of complex: gaps, faded tape and distracting extra markings."
base: complex
marking:
  gaps: 0.15
  fade: 0.2
  distractors: 12
