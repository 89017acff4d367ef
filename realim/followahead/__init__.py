"""The follow-ahead task score: does a forecast help the robot keep the person in its rear camera's view?

One module per idea: `robot` (the base as a unicycle, its limits, the footprint check), `view` (the rear camera,
projection and wall occlusion), `body` (the body model and the per-frame view figures), `myopic` (the Kalman +
reactive lower bound), `dp` (the dynamic-programming planner), `task` (episodes, the three controllers, the
record), `table` (the record's types and Table III's layout). docs/followahead.md describes the task.
"""

__all__ = ["body", "dp", "myopic", "robot", "table", "task", "view"]
