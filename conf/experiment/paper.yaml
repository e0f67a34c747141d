# @package _global_
# The paper's scale (appendix): ~40 h of random-walk data on the six training roads (both
# directions, ~20% on the test carpet), a 500k FIFO buffer filled from 100k, batch 128,
# 5M GVF updates then 5M BCQ updates, paper-sized networks; the full test grid of 300 s runs.
# Days of compute on a CPU: for users with the hardware.
out: outputs/paper
train_roads: [circle, rectangle, triangle, kidney, serpent, figure8]
seconds_per_bag: 10000.0
train_overrides: []
eval_roads: [rectangle_round, oval, complex, rectangle_round-D, oval-D, complex-D]
eval_speeds: [0.25, 0.4]
eval_directions: [ccw, cw]
eval_seconds: 300.0
keep_freed_memory: true  # gvfrl.malloc: faster updates with the paper-sized networks
notice: ""
