name: e-track-4
world: torcs
split: train
shape: spline
control_points:
- [470.8, 0.0]
- [461.1, 173.6]
- [351.7, 319.7]
- [195.7, 429.6]
- [0.0, 425.1]
- [-139.9, 307.0]
- [-261.1, 237.3]
- [-432.6, 162.9]
- [-523.0, 0.0]
- [-497.8, -187.5]
- [-366.2, -332.9]
- [-163.6, -359.2]
- [-0.0, -351.4]
- [170.1, -373.3]
- [327.7, -297.9]
- [407.0, -153.3]
lane_width: 12
surface: asphalt
roadside: grass
marking: {line_width: 0.5, brightness: 220}
description: 'Training: long twisty track.'
