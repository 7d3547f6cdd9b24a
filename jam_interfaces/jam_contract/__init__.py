"""The topic contract of the jammer system (names, types, QoS) and the codecs between its
messages and the core's records. records.py needs no ROS; codecs.py and qos() need rclpy."""
