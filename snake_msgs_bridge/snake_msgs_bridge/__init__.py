"""
Message layouts, topic names and QoS, process isolation and MCAP record/replay.

This package is robot-agnostic and sits at the bottom of the stack: it knows ROS message
layouts but nothing of the robot's numbers; callers pass the joint names they expect.
"""
