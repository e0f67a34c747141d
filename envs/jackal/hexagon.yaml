name: hexagon
world: jackal
split: validation
shape: polygon
control_points: [[2.4, 0.0], [1.2, 1.7], [-1.2, 1.7], [-2.4, 0.0], [-1.2, -1.7], [1.2, -1.7]]
corner_radius: 0.45
lane_width: 0.76
surface: carpet_b
description: "Validation road 1, a hexagon with rounded corners (choices are made on it, never on the test roads)."
