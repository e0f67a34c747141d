name: kidney-D
world: jackal
split: train_extra
shape: spline
control_points: [[-2.4, 0.0], [-1.8, -1.5], [0.0, -1.8], [1.8, -1.5], [2.4, 0.0], [1.6, 1.4], [0.6, 0.6], [-0.6, 0.6], [-1.6, 1.4]]
lane_width: 0.76
surface: carpet_a
description: "Damaged training variant of kidney (issue 26, section 10): the same road and floor, gaps 0.2, faded 0.1, 8 stray marks; a training road beyond the paper (which trained on intact tape only)."
base: kidney
marking:
  gaps: 0.2
  fade: 0.1
  distractors: 8
