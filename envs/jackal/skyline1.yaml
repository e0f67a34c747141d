name: skyline1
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
description: 'Generated training road (python -m gvfrl.sim.road_gen --seed 1 --name skyline1): a skyline
  loop, 7 corners turning with the counter-clockwise loop and 3 against it.'
