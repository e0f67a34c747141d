name: kidney
world: jackal
split: train
shape: spline
control_points: [[-2.4, 0.0], [-1.8, -1.5], [0.0, -1.8], [1.8, -1.5], [2.4, 0.0], [1.6, 1.4], [0.6, 0.6], [-0.6, 0.6], [-1.6, 1.4]]
lane_width: 0.76
surface: carpet_a
description: "Training road 4 (complex), a kidney shape with one inward (right-hand) bend."
