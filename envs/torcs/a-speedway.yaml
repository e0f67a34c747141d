name: a-speedway
world: torcs
split: test
shape: spline
control_points:
- [600.7, 0.0]
- [427.4, 213.7]
- [0.0, 297.3]
- [-422.8, 211.4]
- [-606.5, 0.0]
- [-422.8, -211.4]
- [-0.0, -299.0]
- [424.0, -212.0]
lane_width: 15
surface: asphalt_dark
roadside: concrete
marking: {line_width: 0.5, brightness: 220, curbs: true}
description: 'Test: a near-oval speedway; dark asphalt, concrete walls, kerbs: looks unlike training.'
