"""Static transforms: the /tf_static tree merged across messages and files, and lookups along it.

/tf_static is latched: each publisher (robot_state_publisher, each camera driver) sends one message, and
split bags may carry them only in the first file. Transforms are merged by child frame; a frame published
with two parents (realsense-ros with align_depth gives the colour optical frame two, with identical values)
keeps the first.
"""

from typing import Any

import numpy as np

from realim.errors import ConvertError
from realim.raw.rosmsgs import transforms_from_quaternions
from realim.typing import NDArrayF64

__all__ = ["StaticTree"]


class StaticTree:
    """Parent and transform (T_parent_child) of every frame seen on /tf_static."""

    def __init__(self) -> None:
        self.parent: dict[str, tuple[str, NDArrayF64]] = {}

    def add_message(self, msg: Any) -> None:
        """Merge a tf2_msgs/TFMessage."""
        if not msg.transforms:
            return
        xyz = np.array(
            [[t.transform.translation.x, t.transform.translation.y, t.transform.translation.z] for t in msg.transforms]
        )
        quat = np.array(
            [
                [t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w]
                for t in msg.transforms
            ]
        )
        for t, T in zip(msg.transforms, transforms_from_quaternions(xyz, quat, "/tf_static"), strict=True):
            self.parent.setdefault(t.child_frame_id.lstrip("/"), (t.header.frame_id.lstrip("/"), T))

    def _to_root(self, frame: str) -> list[tuple[str, NDArrayF64]]:
        """[(frame, T_frame_start), ...] from `frame` up to its root, the start first."""
        chain, T, seen = [(frame, np.eye(4))], np.eye(4), {frame}
        while frame in self.parent:
            parent, T_parent_child = self.parent[frame]
            if parent in seen:
                break
            T = T_parent_child @ T
            chain.append((parent, T))
            seen.add(parent)
            frame = parent
        return chain

    def lookup(self, target: str, source: str) -> NDArrayF64:
        """(4, 4) T_target_source: maps points from `source` into `target`.

        Raises:
            ConvertError: the two frames are not connected by static transforms.
        """
        up_source = self._to_root(source.lstrip("/"))
        up_target = dict(self._to_root(target.lstrip("/")))
        for frame, T_frame_source in up_source:
            if frame in up_target:
                T_frame_target = up_target[frame]
                return np.linalg.inv(T_frame_target) @ T_frame_source
        frames = ", ".join(sorted(self.parent)) or "none"
        msg = (
            f"/tf_static does not connect '{source}' to '{target}' (frames with a static parent: {frames}); "
            "is /tf_static recorded?"
        )
        raise ConvertError(msg)
