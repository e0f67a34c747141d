name: oval-D
world: jackal
split: test
shape: spline
control_points: [[2.5, 0.0], [1.77, 1.06], [0.0, 1.5], [-1.77, 1.06], [-2.5, 0.0], [-1.77, -1.06], [0.0, -1.5], [1.77, -1.06]]
lane_width: 0.76
surface: carpet_b
description: "Damaged variant of oval: gaps and faded stretches of tape."
base: oval
marking:
  gaps: 0.15
  fade: 0.2
