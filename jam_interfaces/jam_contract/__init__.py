"""The topic contract of the jammer system (names, types, QoS) and the codecs between its
messages and the core's records, the nodes' typed parameters (params.py) and their executor and spin
loop (executors.py). records.py needs no ROS; the rest needs rclpy."""
