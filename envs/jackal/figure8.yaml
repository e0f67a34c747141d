name: figure8
world: jackal
split: train
shape: spline
control_points: [[0.0, 0.0], [1.3, 1.3], [2.6, 1.0], [3.1, 0.0], [2.6, -1.0], [1.3, -1.3], [0.0, 0.0], [-1.3, 1.3], [-2.6, 1.0], [-3.1, 0.0], [-2.6, -1.0], [-1.3, -1.3]]
lane_width: 0.76
crossing: true
surface: carpet_a
description: "Training road 6 (complex), a figure-8 that crosses itself at the origin."
