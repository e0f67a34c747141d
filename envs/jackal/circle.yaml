name: circle
world: jackal
split: train
shape: circle
center: [0.0, 0.0]
radius: 1.6
lane_width: 0.76
surface: carpet_a
description: "Training road 1, a circle of 1.6 m radius (constant steering)."
