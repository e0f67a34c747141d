name: g-track-2
world: torcs
split: train
shape: spline
control_points:
- [281.8, 0.0]
- [291.1, 140.1]
- [168.1, 242.7]
- [0.0, 290.1]
- [-150.2, 216.8]
- [-217.3, 104.5]
- [-300.4, 0.0]
- [-283.4, -136.4]
- [-184.5, -266.3]
- [-0.0, -264.8]
- [142.1, -205.1]
- [252.7, -121.6]
lane_width: 11
surface: asphalt
roadside: grass
marking: {line_width: 0.5, brightness: 220}
description: 'Training: mixed medium and tight bends.'
