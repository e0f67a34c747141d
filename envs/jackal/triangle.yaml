name: triangle
world: jackal
split: train
shape: polygon
control_points: [[-2.2, -1.5], [2.2, -1.5], [0.0, 2.0]]
corner_radius: 0.35
lane_width: 0.76
surface: carpet_a
description: "Training road 3, a triangle with tight rounded corners (a third simple shape)."
