name: rectangle_round-D
world: jackal
split: test
shape: polygon
control_points: [[-2.1, -1.5], [2.1, -1.5], [2.1, 1.5], [-2.1, 1.5]]
corner_radius: 0.6
lane_width: 0.76
surface: carpet_b
description: "Damaged variant of rectangle_round: gaps and faded stretches of tape."
base: rectangle_round
marking:
  gaps: 0.15
  fade: 0.2
