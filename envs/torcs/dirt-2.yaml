name: dirt-2
world: torcs
split: train
shape: spline
control_points:
- [269.0, 0.0]
- [231.6, 100.3]
- [114.1, 148.3]
- [0.0, 148.1]
- [-110.2, 143.2]
- [-243.7, 105.5]
- [-262.5, 0.0]
- [-203.3, -88.0]
- [-111.2, -144.5]
- [-0.0, -173.3]
- [118.7, -154.2]
- [197.4, -85.5]
lane_width: 10
surface: dirt
roadside: grass
marking: {line_width: 0.5, brightness: 215}
description: 'Training: dirt road, low grip.'
