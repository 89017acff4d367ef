"""Raw recordings (ROS bags, MCAP, rtabmap databases) to canonical sequences."""
