"""A tree of rigid transforms (ROS /tf_static, REP-105): where one frame is in another.

Edges are (parent, child, translation, rotation): a point p in the child frame is at R p + t in the
parent (geometry_msgs/Transform of a TransformStamped, rotation as an xyzw quaternion). Any two frames
connected through the tree, in either direction, give ``pose_in(target, frame)``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike

from .frames import R_from_quaternion

__all__ = ['TransformTree']


class TransformTree:
    """Frames connected by rigid transforms; ``pose_in(target, frame)`` = (R, t), p_target = R p_frame + t."""

    def __init__(self, edges: Iterable[tuple[str, str, ArrayLike, ArrayLike]]) -> None:
        self._links: dict[str, list[tuple[str, np.ndarray, np.ndarray]]] = {}
        for parent, child, translation, rotation in edges:
            R = R_from_quaternion(np.asarray(rotation, dtype=float))
            t = np.asarray(translation, dtype=float)
            self._links.setdefault(parent, []).append((child, R, t))  # child -> parent
            self._links.setdefault(child, []).append((parent, R.T, -R.T @ t))  # parent -> child

    @property
    def frames(self) -> list[str]:
        return list(self._links)

    def pose_in(self, target: str, frame: str) -> tuple[np.ndarray, np.ndarray] | None:
        """(R (3, 3), t (3,)) of ``frame`` in ``target``, or None when they are not connected."""
        if frame == target:
            return np.eye(3), np.zeros(3)
        if target not in self._links or frame not in self._links:
            return None
        # breadth first from target: pose of each reached frame in target
        reached = {target: (np.eye(3), np.zeros(3))}
        queue = deque([target])
        while queue:
            here = queue.popleft()
            R_here, t_here = reached[here]
            for other, R, t in self._links[here]:
                if other in reached:
                    continue
                # (R, t) maps 'other' into 'here' when 'other' is a child; the stored inverse otherwise
                reached[other] = (R_here @ R, R_here @ t + t_here)
                if other == frame:
                    return reached[other]
                queue.append(other)
        return None
