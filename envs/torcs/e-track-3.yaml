name: e-track-3
world: torcs
split: train
shape: spline
control_points:
- [473.2, 0.0]
- [420.2, 121.3]
- [312.6, 270.7]
- [0.0, 291.3]
- [-246.4, 213.4]
- [-399.3, 115.3]
- [-534.5, 0.0]
- [-512.6, -148.0]
- [-254.1, -220.1]
- [-0.0, -268.9]
- [279.0, -241.6]
- [462.0, -133.4]
lane_width: 13
surface: asphalt
roadside: sand
marking: {line_width: 0.5, brightness: 220}
description: 'Training: fast sweeping bends, sand roadside.'
