# The Real-IM robot (Jiang et al. 2024, supplementary material), as its ROS1 Noetic recordings show it.
# Front RealSense D455: colour 640x480 @ 15 Hz + aligned depth + IMU, feeding rtabmap's visual odometry, fused
# with the IMU by a robot_localization UKF into /odometry/filtered. Rear D435 in portrait, 5 deg up, facing the
# person: colour 1280x720 @ 30 Hz + aligned depth (clipped at 6 m); YOLOv8-pose on it at 15 Hz.
# Topic names are realsense-ros 2.3 (ros1-legacy) under the camera namespaces cam_front and cam_rear; image
# topics name the base topic, image_transport adds /compressed or /compressedDepth. Intrinsics and mounts are
# what the simulator uses (typical factory values, estimated heights); the converter reads the recorded
# camera_info and /tf_static instead. docs/convert.md describes every field.
format: realim-rig
format_version: 1
name: jiang2024
description: Real-IM follow-ahead robot (front D455 for rtabmap SLAM, rear D435 portrait on the person)
frames:
  map: map
  odom: odom
  base: base_link
cameras:
  front:
    role: slam
    model: Intel RealSense D455
    namespace: cam_front
    width: 640
    height: 480
    rate_hz: 15
    intrinsics: {fx: 385.0, fy: 385.0, cx: 320.0, cy: 240.0, distortion: [0.0, 0.0, 0.0, 0.0, 0.0]}
    color:
      topic: /cam_front/color/image_raw
      info_topic: /cam_front/color/camera_info
      transport: compressed
    depth:
      topic: /cam_front/aligned_depth_to_color/image_raw
      info_topic: /cam_front/aligned_depth_to_color/camera_info
      transport: compressedDepth
      max_m: 10.0
    imu: {topic: /cam_front/imu, rate_hz: 200}
    mount: {xyz_m: [0.25, 0.0, 1.2], yaw_deg: 0.0, tilt_up_deg: 0.0, roll_deg: 0.0}
  rear:
    role: person
    model: Intel RealSense D435
    namespace: cam_rear
    width: 1280
    height: 720
    rate_hz: 30
    intrinsics: {fx: 910.0, fy: 910.0, cx: 640.0, cy: 360.0, distortion: [0.04, -0.06, 0.0002, -0.0004, 0.015]}
    color:
      topic: /cam_rear/color/image_raw
      info_topic: /cam_rear/color/camera_info
      transport: compressed
    depth:
      topic: /cam_rear/aligned_depth_to_color/image_raw
      info_topic: /cam_rear/aligned_depth_to_color/camera_info
      transport: compressedDepth
      max_m: 6.0
    mount: {xyz_m: [-0.25, 0.0, 1.0], yaw_deg: 180.0, tilt_up_deg: 5.0, roll_deg: 90.0}
keypoints:
  source: topic
  topic: /yolov8/keypoints
  type: realim_msgs/msg/PersonKeypoints
  rate_hz: 15
  camera: rear
  detector: yolov8
odometry: {topic: /odometry/filtered, rate_hz: 30, child_frame: base_link}
visual_odometry: {topic: /rtabmap/odom, rate_hz: 15, child_frame: base_link}
grid_map: {topic: /rtabmap/grid_map, rate_hz: 0.2}
tf: {topic: /tf, static_topic: /tf_static, rate_hz: 20}
# The base (not in the paper): Sim-IM's robot (docs/sim/walkers-and-robot.md), a 0.3 m disc, forward only,
# 2 m/s and 1.5 rad/s at most; the follow-ahead task drives it within these.
base: {footprint_radius_m: 0.3, v_max_mps: 2.0, w_max_rad_s: 1.5}
rtabmap:
  keyframe_rate_hz: 1.0
  # The paper's settings, written into the database's Info.parameters; the rest are rtabmap 0.20 defaults.
  parameters:
    Rtabmap/DetectionRate: "15"
    Reg/Force3DoF: "true"
    Reg/Strategy: "0"
    Kp/MaxDepth: "5"
    Vis/MinInliers: "8"
    Grid/RangeMin: "0.6"
    Grid/RangeMax: "6"
    Grid/MaxGroundHeight: "0.2"
    Grid/MaxObstacleHeight: "2.0"
    Grid/CellSize: "0.05"
    Grid/FromDepth: "true"
    RGBD/LinearUpdate: "0.1"
    RGBD/AngularUpdate: "0.1"
