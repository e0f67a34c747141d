name: oval
world: jackal
split: test
shape: spline
control_points: [[2.5, 0.0], [1.77, 1.06], [0.0, 1.5], [-1.77, 1.06], [-2.5, 0.0], [-1.77, -1.06], [0.0, -1.5], [1.77, -1.06]]
lane_width: 0.76
surface: carpet_b
description: "Test road 2, an ellipse (2.5 x 1.5 m semi-axes): the steering must be modulated."
