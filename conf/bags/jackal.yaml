# Topic / message type / field mapping of the Jackal's bags (the defaults of
# gvfrl.bags.config.BagTopicsConfig, spelled out). Copy this file to conf/bags/<robot>.yaml and
# select it with `bags=<robot>` to process bags recorded with other names or types.
# A field is {path: dotted.attribute.path, scale: 1.0, offset: 0.0}; value = scale * field + offset.
# A quaternion path (pose orientation) yields its yaw first.
defaults:
  - bags_schema
  - _self_

camera:
  topic: /camera/image_color/compressed
  msgtype: sensor_msgs/msg/CompressedImage   # or sensor_msgs/msg/Image (mono8/bgr8/rgb8...)
  stamp: header
  required: true
pose:
  topic: /amcl_pose
  msgtype: geometry_msgs/msg/PoseWithCovarianceStamped
  stamp: header
  fields:
    x: {path: pose.pose.position.x}
    y: {path: pose.pose.position.y}
    yaw: {path: pose.pose.orientation}
imu:
  topic: /imu/data
  msgtype: sensor_msgs/msg/Imu
  stamp: header
  required: false
  fields:
    yaw_rate: {path: angular_velocity.z}
    accel_x: {path: linear_acceleration.x}
action:
  topic: /cmd_drive
  msgtype: ackermann_msgs/msg/AckermannDriveStamped
  stamp: header
  fields:
    steer: {path: drive.steering_angle}   # rad, + left
    speed: {path: drive.speed}            # target speed, m/s
msg_defs: {}
