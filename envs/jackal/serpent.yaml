name: serpent
world: jackal
split: train
shape: spline
control_points: [[-2.8, -1.2], [-1.4, -2.0], [0.0, -1.0], [1.4, -2.0], [2.8, -1.2], [2.8, 1.2], [1.4, 2.0], [0.0, 1.0], [-1.4, 2.0], [-2.8, 1.2]]
lane_width: 0.76
surface: carpet_a
description: "Training road 5 (complex), alternating left and right bends on both long sides."
