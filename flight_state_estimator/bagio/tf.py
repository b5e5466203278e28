"""Rigid transforms of a bag: /tf_static, and the pairs of /tf that never move (REP-105)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from . import messages as m
from .opening import open_bag

__all__ = ['read_static_transforms', 'static_transforms']


def read_static_transforms(path: str | Path) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """(parent, child, translation (3,) m, rotation xyzw (4,)) of every transform on /tf_static, and on
    /tf those of frame pairs that never move (the first of each); [] without either topic."""
    with open_bag(path) as reader:
        return static_transforms(reader)


def static_transforms(reader: Any) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """``read_static_transforms`` of an open bag (``opening.open_bag``)."""
    connections = [c for c in reader.connections
                   if c.topic in ('/tf_static', '/tf') and c.msgtype == m.TF_MESSAGE]
    if not connections:  # rosbags reads every message for an empty list
        return []
    out: dict[tuple[str, str], tuple[np.ndarray, np.ndarray]] = {}
    moving: dict[tuple[str, str], list] = {}
    for c, _, raw in reader.messages(connections=connections):
        for tf in reader.deserialize(raw, c.msgtype).transforms:
            key = (str(tf.header.frame_id).lstrip('/'), str(tf.child_frame_id).lstrip('/'))
            tr, q = tf.transform.translation, tf.transform.rotation
            value = (np.array([tr.x, tr.y, tr.z]), np.array([q.x, q.y, q.z, q.w]))
            if c.topic == '/tf_static':
                out.setdefault(key, value)
            else:
                moving.setdefault(key, []).append(value)
    for key, values in moving.items():  # a /tf pair that never moves is a static mount too
        if key in out:
            continue
        translations = np.array([v[0] for v in values])
        quaternions = np.array([v[1] * np.sign(v[1][3] or 1.0) for v in values])
        if np.ptp(translations, axis=0).max() < 1e-6 and np.ptp(quaternions, axis=0).max() < 1e-6:
            out[key] = values[0]
    return [(parent, child, t, q) for (parent, child), (t, q) in out.items()]
