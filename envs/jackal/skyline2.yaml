name: skyline2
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
description: 'Generated training road (python -m gvfrl.sim.road_gen --seed 2 --name skyline2): a skyline
  loop, 9 corners turning with the counter-clockwise loop and 5 against it.'
