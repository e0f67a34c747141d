name: g-track-1
world: torcs
split: train
shape: spline
control_points:
- [387.7, 0.0]
- [349.0, 156.0]
- [132.8, 251.5]
- [-139.7, 264.6]
- [-304.6, 136.2]
- [-387.7, 0.0]
- [-340.2, -152.1]
- [-145.6, -275.8]
- [124.4, -235.6]
- [324.0, -144.9]
lane_width: 12
surface: asphalt
roadside: grass
marking: {line_width: 0.5, brightness: 220}
description: 'Training: long straights and medium bends.'
