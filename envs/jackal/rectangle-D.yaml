name: rectangle-D
world: jackal
split: train_extra
shape: polygon
control_points: [[-2.0, -1.4], [2.0, -1.4], [2.0, 1.4], [-2.0, 1.4]]
corner_radius: 0.0
lane_width: 0.76
surface: carpet_a
description: "Damaged training variant of rectangle (issue 26, section 10): the same road and floor, gaps 0.1, faded 0.3; a training road beyond the paper (which trained on intact tape only)."
base: rectangle
marking:
  gaps: 0.1
  fade: 0.3
