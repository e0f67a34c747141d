name: rectangle_round
world: jackal
split: test
shape: polygon
control_points: [[-2.1, -1.5], [2.1, -1.5], [2.1, 1.5], [-2.1, 1.5]]
corner_radius: 0.6
lane_width: 0.76
surface: carpet_b
description: "Test road 1, a rectangle whose four corners are rounded (the closest to training)."
