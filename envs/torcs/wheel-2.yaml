name: wheel-2
world: torcs
split: test
shape: spline
control_points:
- [371.2, 0.0]
- [329.5, 144.3]
- [235.4, 268.3]
- [82.8, 329.7]
- [-74.6, 297.1]
- [-205.8, 234.6]
- [-288.8, 126.5]
- [-335.0, 0.0]
- [-354.3, -155.1]
- [-244.9, -279.2]
- [-80.0, -318.8]
- [75.0, -298.8]
- [191.2, -217.9]
- [298.4, -130.6]
lane_width: 12
surface: concrete
roadside: gravel
marking: {line_width: 0.5, brightness: 220, dashed_center: true, curbs: true}
description: 'Test: concrete surface, gravel roadside, centre line: looks unlike training.'
