name: stairs-D
world: jackal
split: validation
shape: polygon
control_points: [[-2.5, -1.6], [2.5, -1.6], [2.5, 1.6], [1.2, 1.6], [1.2, 0.5], [-0.1, 0.5], [-0.1, -0.5], [-2.5, -0.5]]
corner_radius: 0.3
lane_width: 0.76
surface: carpet_b
description: "Damaged variant of stairs (validation): gaps, faded tape and distracting extra markings, the damage of complex-D."
base: stairs
marking:
  gaps: 0.15
  fade: 0.2
  distractors: 12
