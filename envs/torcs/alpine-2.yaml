name: alpine-2
world: torcs
split: test
shape: spline
control_points:
- [329.7, 0.0]
- [264.7, 96.3]
- [200.2, 168.0]
- [125.8, 217.9]
- [41.1, 233.3]
- [-47.8, 270.8]
- [-180.9, 313.4]
- [-302.4, 253.7]
- [-327.6, 119.2]
- [-299.4, 0.0]
- [-251.0, -91.3]
- [-177.0, -148.5]
- [-117.4, -203.3]
- [-51.5, -292.2]
- [58.5, -331.7]
- [161.3, -279.4]
- [247.4, -207.6]
- [326.2, -118.7]
lane_width: 10
surface: asphalt
roadside: snow
marking: {line_width: 0.5, brightness: 250}
description: 'Test: narrow twisty mountain road between snow: looks unlike training.'
