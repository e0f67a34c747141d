name: g-track-3
world: torcs
split: train
shape: spline
control_points:
- [269.3, 0.0]
- [247.1, 107.1]
- [185.6, 209.5]
- [83.1, 327.7]
- [-76.5, 301.5]
- [-168.9, 190.6]
- [-235.2, 102.0]
- [-252.0, 0.0]
- [-271.2, -117.6]
- [-218.3, -246.4]
- [-69.2, -272.8]
- [69.8, -275.3]
- [197.2, -222.6]
- [239.2, -103.7]
lane_width: 12
surface: asphalt
roadside: grass
marking: {line_width: 0.5, brightness: 220}
description: 'Training: many bends of varying curvature.'
