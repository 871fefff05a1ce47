"""Read recordings: ROS 1, ROS 2 and MCAP containers, topics, frame decoding, GNSS messages."""
