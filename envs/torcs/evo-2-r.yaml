name: evo-2-r
world: torcs
split: test
shape: spline
control_points:
- [346.1, -136.2]
- [247.9, -269.4]
- [53.4, -330.0]
- [-158.1, -312.7]
- [-237.0, -157.4]
- [-296.8, -54.9]
- [-401.7, 74.3]
- [-335.6, 223.0]
- [-166.7, 329.6]
- [45.9, 283.8]
- [194.8, 211.6]
- [351.5, 138.4]
- [356.3, 0.0]
lane_width: 12
surface: asphalt
roadside: grass
marking: {line_width: 0.5, brightness: 220}
description: 'Test: asphalt road course (reverse direction of evo-2).'
