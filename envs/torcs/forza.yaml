name: forza
world: torcs
split: train
shape: spline
control_points:
- [413.1, 0.0]
- [328.4, 129.3]
- [257.5, 279.7]
- [54.1, 334.3]
- [-145.1, 286.9]
- [-339.5, 225.6]
- [-433.7, 80.2]
- [-443.6, -82.0]
- [-300.7, -199.8]
- [-126.0, -249.3]
- [56.0, -345.6]
- [276.7, -300.6]
- [403.0, -158.6]
lane_width: 14
surface: asphalt
roadside: grass
marking: {line_width: 0.5, brightness: 220}
description: 'Training: wide fast track.'
