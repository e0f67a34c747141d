name: peanut
world: jackal
split: validation
shape: spline
control_points: [[-2.6, 0.0], [-1.9, -1.4], [-0.6, -1.2], [0.0, -0.95], [0.6, -1.2], [1.9, -1.4], [2.6, 0.0], [1.9, 1.4], [0.6, 1.2], [0.0, 0.95], [-0.6, 1.2], [-1.9, 1.4]]
lane_width: 0.76
surface: carpet_b
description: "Validation road 3, a peanut: smooth bends of changing curvature, two inward waists."
