name: spring
world: torcs
split: test
shape: spline
control_points:
- [735.5, 0.0]
- [655.3, 159.7]
- [527.1, 287.2]
- [391.0, 403.6]
- [219.3, 506.3]
- [0.0, 557.8]
- [-235.9, 544.6]
- [-456.6, 471.4]
- [-617.5, 336.5]
- [-680.4, 165.8]
- [-675.8, 0.0]
- [-646.8, -157.6]
- [-568.3, -309.7]
- [-415.3, -428.7]
- [-218.1, -503.4]
- [-0.0, -543.7]
- [231.0, -533.1]
- [440.4, -454.6]
- [602.7, -328.4]
- [712.4, -173.6]
lane_width: 12
surface: asphalt
roadside: grass
marking: {line_width: 0.5, brightness: 220}
description: 'Test: the longest track, many bends.'
