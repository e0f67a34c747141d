name: complex
world: jackal
split: test
shape: polygon
control_points: [[-2.6, -1.6], [2.6, -1.6], [2.6, 0.2], [1.4, 0.2], [1.4, 1.6], [-0.2, 1.6], [-0.2, 0.4], [-1.3, 0.4], [-1.3, 1.6], [-2.6, 1.6]]
corner_radius: 0.3
lane_width: 0.76
surface: carpet_b
description: "Test road 3, several sudden left and right turns unlike any training road."
