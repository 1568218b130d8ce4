rosbag2_bagfile_information:
  version: 8
  storage_identifier: mcap
  duration:
    nanoseconds: 5133333333
  starting_time:
    nanoseconds_since_epoch: 1767225600000000000
  message_count: 172
  topics_with_message_count:
  - topic_metadata:
      name: /zed/zed_node/rgb/camera_info
      type: sensor_msgs/msg/CameraInfo
      serialization_format: cdr
      offered_qos_profiles: ''
      type_description_hash: ''
    message_count: 16
  - topic_metadata:
      name: /zed/zed_node/rgb/image_rect_color
      type: sensor_msgs/msg/Image
      serialization_format: cdr
      offered_qos_profiles: ''
      type_description_hash: ''
    message_count: 78
  - topic_metadata:
      name: /zed/zed_node/depth/depth_registered
      type: sensor_msgs/msg/Image
      serialization_format: cdr
      offered_qos_profiles: ''
      type_description_hash: ''
    message_count: 78
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - zed_0.mcap
  files:
  - path: zed_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1767225600000000000
    duration:
      nanoseconds: 5133333333
    message_count: 172
  custom_data: {}
  ros_distro: humble
