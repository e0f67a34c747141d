# The Jackal mapping with commands recorded as geometry_msgs/Twist (e.g. /cmd_vel).
# Twist has no header: its stamps are the bag's receive times. steer = scale * angular.z:
# with scale 1 the "steering" column holds the commanded yaw rate (rad/s); set scale to turn it
# into the steering angle your controller used (see docs/bags.md).
defaults:
  - jackal
  - _self_

action:
  topic: /cmd_vel
  msgtype: geometry_msgs/msg/Twist
  stamp: bag
  fields:
    steer: {path: angular.z, scale: 1.0}
    speed: {path: linear.x}
