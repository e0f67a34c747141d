name: dirt-4
world: torcs
split: test
shape: spline
control_points:
- [252.0, 0.0]
- [301.8, 130.7]
- [185.2, 240.5]
- [0.0, 242.3]
- [-157.8, 204.9]
- [-238.7, 103.3]
- [-277.4, 0.0]
- [-247.0, -106.9]
- [-178.9, -232.4]
- [-0.0, -296.7]
- [149.4, -194.1]
- [211.5, -91.6]
lane_width: 10
surface: dirt
roadside: sand
marking: {line_width: 0.5, brightness: 215}
description: 'Test: dirt road with sand roadside.'
