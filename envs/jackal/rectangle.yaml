name: rectangle
world: jackal
split: train
shape: polygon
control_points: [[-2.0, -1.4], [2.0, -1.4], [2.0, 1.4], [-2.0, 1.4]]
corner_radius: 0.0
lane_width: 0.76
surface: carpet_a
description: "Training road 2, a 4.0 x 2.8 m rectangle with sharp (rectangular) corners."
