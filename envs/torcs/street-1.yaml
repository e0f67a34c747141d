name: street-1
world: torcs
split: train
shape: spline
control_points:
- [337.4, 0.0]
- [266.0, 90.2]
- [119.1, 171.0]
- [-115.2, 165.4]
- [-294.0, 99.7]
- [-348.9, 0.0]
- [-283.9, -96.3]
- [-106.1, -152.5]
- [121.4, -174.4]
- [304.3, -103.2]
lane_width: 11
surface: asphalt
roadside: concrete
marking: {line_width: 0.5, brightness: 220}
description: 'Training: street circuit between concrete.'
