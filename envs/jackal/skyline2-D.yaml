name: skyline2-D
world: jackal
split: train_extra
shape: polygon
control_points:
- [-2.657, -1.539]
- [-1.307, -1.539]
- [-1.307, -0.504]
- [-0.259, -0.504]
- [-0.259, -1.539]
- [2.657, -1.539]
- [2.657, 1.539]
- [1.299, 1.539]
- [1.299, 0.618]
- [-0.019, 0.618]
- [-0.019, 1.539]
- [-1.295, 1.539]
- [-1.295, 0.392]
- [-2.657, 0.392]
corner_radius: 0.339
lane_width: 0.76
surface: carpet_a
description: "Damaged training variant of skyline2 (issue 26, section 10): the same road and floor, gaps 0.15, faded 0.25, 6 stray marks; a training road beyond the paper (which trained on intact tape only)."
base: skyline2
marking:
  gaps: 0.15
  fade: 0.25
  distractors: 6
