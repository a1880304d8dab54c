//! Robot recordings: MCAP with ROS 1 and ROS 2 messages, TF buffer, time sync, PLY/PCD export.
