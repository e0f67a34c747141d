name: stairs
world: jackal
split: validation
shape: polygon
control_points: [[-2.5, -1.6], [2.5, -1.6], [2.5, 1.6], [1.2, 1.6], [1.2, 0.5], [-0.1, 0.5], [-0.1, -0.5], [-2.5, -0.5]]
corner_radius: 0.3
lane_width: 0.76
surface: carpet_b
description: "Validation road 4, a staircase: sudden left and right turns of 0.3 m radius between 1.0-1.3 m straights, the kind of corner complex (a test road) has and no other validation road does; a different shape from complex."
