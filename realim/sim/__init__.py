"""Sim-IM: procedural buildings, walkers, a follow-ahead robot with the rig's cameras, and its raw recordings.

docs/sim/README.md maps the modules: the world (floorplan, building, planner, walker, actor, gait, bvh), the robot
(robot, odometry, imu, sensors, keypoints), the canonical dataset (synth; secret: a hidden test set from a
secret seed) and the raw recording's stages
(schedule, slam, events, frames, depthpng, prefetch, messages, realsense, rosout, database, manifest, recording).
"""

__all__ = [
    "actor",
    "building",
    "bvh",
    "database",
    "depthpng",
    "events",
    "floorplan",
    "frames",
    "gait",
    "gait_stats",
    "imu",
    "keypoints",
    "manifest",
    "messages",
    "odometry",
    "params",
    "planner",
    "prefetch",
    "realsense",
    "recording",
    "robot",
    "rosout",
    "schedule",
    "secret",
    "sensors",
    "slam",
    "synth",
    "walker",
]
