name: ruudskogen
world: torcs
split: train
shape: spline
control_points:
- [298.4, 0.0]
- [245.0, 129.8]
- [150.6, 207.7]
- [56.7, 273.1]
- [-72.3, 348.5]
- [-175.0, 241.3]
- [-219.8, 116.4]
- [-299.5, 0.0]
- [-273.2, -144.7]
- [-186.7, -257.5]
- [-59.3, -285.7]
- [45.7, -220.5]
- [175.6, -242.2]
- [313.7, -166.2]
lane_width: 12
surface: asphalt
roadside: gravel
marking: {line_width: 0.5, brightness: 220}
description: 'Training: hilly-looking twisty track, gravel roadside.'
