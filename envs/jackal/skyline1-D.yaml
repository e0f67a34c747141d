name: skyline1-D
world: jackal
split: train_extra
shape: polygon
control_points:
- [-2.556, -0.663]
- [0.382, -0.663]
- [0.382, -1.69]
- [2.556, -1.69]
- [2.556, 0.515]
- [1.147, 0.515]
- [1.147, 1.69]
- [-0.222, 1.69]
- [-0.222, 0.788]
- [-2.556, 0.788]
corner_radius: 0.328
lane_width: 0.76
surface: carpet_a
description: "Damaged training variant of skyline1 (issue 26, section 10): the same road and floor, gaps 0.25, faded 0.15, 16 stray marks; a training road beyond the paper (which trained on intact tape only)."
base: skyline1
marking:
  gaps: 0.25
  fade: 0.15
  distractors: 16
