name: hexagon-D
world: jackal
split: validation
shape: polygon
control_points: [[2.4, 0.0], [1.2, 1.7], [-1.2, 1.7], [-2.4, 0.0], [-1.2, -1.7], [1.2, -1.7]]
corner_radius: 0.45
lane_width: 0.76
surface: carpet_b
description: "Damaged variant of hexagon (validation): gaps and faded stretches of tape, the damage of rectangle_round-D and oval-D."
base: hexagon
marking:
  gaps: 0.15
  fade: 0.2
