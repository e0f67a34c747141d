name: lshape
world: jackal
split: validation
shape: polygon
control_points: [[-2.5, -1.6], [2.5, -1.6], [2.5, 0.1], [0.3, 0.1], [0.3, 1.6], [-2.5, 1.6]]
corner_radius: 0.35
lane_width: 0.76
surface: carpet_b
description: "Validation road 2, an L shape with one inward (right-hand) corner and tight rounded corners."
