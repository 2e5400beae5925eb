"""ROS transform trees (``tf2_msgs/msg/TFMessage`` on ``/tf_static`` and ``/tf``) and the one
conversion of a ROS mount into uwfuse's conventions.

A ``geometry_msgs/TransformStamped`` with ``header.frame_id`` P and ``child_frame_id`` C is the
pose of C in P: ``p_P = R p_C + t`` (``translation``, unit quaternion ``rotation`` x, y, z, w).
A chain from the body frame to a sensor frame is composed along the tree, each edge forward or
inverted, so the sensor may hang anywhere below (or beside) the body frame.

ROS conventions (REP 103/105): ``base_link`` and every other body-fixed frame is FLU (x forward,
y left, z up); a frame named ``*_frd`` or ``*_ned`` is FRD. An image's ``frame_id`` is its
optical frame (x right, y down, z forward), the same axes as uwfuse's camera frame. uwfuse's body
and sonar frames are FRD (docs/design.md), so with ``F = diag(1, -1, -1)``:
``T_body_sensor = F_body · T_ros · S``, ``F_body = F`` for an FLU body frame (else I),
``S = I`` for a camera (optical) and ``S = F`` for an FLU sonar frame (I for an FRD one).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uwfuse.geometry import inv_T, make_T, quat_wxyz_to_matrix_batch

TF_MESSAGE = "tf2_msgs/msg/TFMessage"
#: FLU ↔ FRD (its own inverse), as a 4×4 transform
FLIP = np.diag([1.0, -1.0, -1.0, 1.0])
#: /tf samples of an edge at most this far (ns) from the wanted time are used
TF_WINDOW_NS = 5_000_000_000


def is_frd(frame: str) -> bool:
    """Whether a ROS frame's name says FRD axes (``*_frd``, ``*_ned``); else REP 103's FLU."""
    f = frame.lower()
    return f.endswith("_frd") or f.endswith("_ned")


def looks_optical(frame: str) -> bool:
    """Whether a camera frame id's name says it is an optical frame (x right, y down, z out)."""
    return "optical" in frame.lower()


def ros_to_uwfuse(T_ros: np.ndarray, kind: str, body_frame: str, sensor_frame: str) -> np.ndarray:
    """A sensor mount composed in ROS conventions (pose of ``sensor_frame`` in ``body_frame``)
    → uwfuse's ``T_body_sensor`` (body FRD; camera optical, sonar FRD). ``kind``: camera/sonar;
    any other keeps the sensor frame's own axes (``S = I``: a DVL's velocity frame)."""
    left = FLIP if not is_frd(body_frame) else np.eye(4)
    right = FLIP if kind == "sonar" and not is_frd(sensor_frame) else np.eye(4)
    return left @ np.asarray(T_ros, dtype=float) @ right


def transform_matrix(tr: Any) -> np.ndarray:
    """``geometry_msgs/Transform`` → 4×4 (quaternion normalized; a zero one is ValueError)."""
    t, q = tr.translation, tr.rotation
    wxyz = np.array([q.w, q.x, q.y, q.z], dtype=float)
    xyz = np.array([t.x, t.y, t.z], dtype=float)
    n = float(np.linalg.norm(wxyz))
    if not (np.isfinite(wxyz).all() and np.isfinite(xyz).all() and n > 1e-9):
        raise ValueError("transform not finite or zero quaternion")
    return make_T(quat_wxyz_to_matrix_batch((wxyz / n)[None])[0], xyz)


@dataclass
class TfTree:
    """Static edges (child → (parent, T_parent_child)) and dynamic samples (child → parent →
    [(stamp_ns, T)]) of one log; :meth:`lookup` composes a chain at a time."""

    static: dict[str, tuple[str, np.ndarray]] = field(default_factory=dict)
    dynamic: dict[tuple[str, str], list[tuple[int, np.ndarray]]] = field(default_factory=dict)
    #: transforms that could not be read (malformed, zero quaternion)
    bad: int = 0

    def add(self, msg: Any, static: bool) -> None:
        """Every transform of one ``TFMessage`` (a later static one for a child replaces it)."""
        for ts in getattr(msg, "transforms", []) or []:
            try:
                parent = str(ts.header.frame_id).lstrip("/")
                child = str(ts.child_frame_id).lstrip("/")
                T = transform_matrix(ts.transform)
                st = ts.header.stamp
                t_ns = int(st.sec) * 1_000_000_000 + int(st.nanosec)
            except (AttributeError, TypeError, ValueError):
                self.bad += 1
                continue
            if not parent or not child or parent == child:
                self.bad += 1
                continue
            if static:
                self.static[child] = (parent, T)
            else:
                self.dynamic.setdefault((parent, child), []).append((t_ns, T))

    def edges(self) -> list[tuple[str, str, str]]:
        """(parent, child, "static" | "dynamic") of every edge seen, sorted."""
        out = {(p, c, "static") for c, (p, _) in self.static.items()}
        out |= {(p, c, "dynamic") for (p, c) in self.dynamic}
        return sorted(out)

    def frames(self) -> set[str]:
        return {f for p, c, _ in self.edges() for f in (p, c)}

    def _edge_at(self, parent: str, child: str, t_ns: int | None) -> np.ndarray | None:
        """T_parent_child at ``t_ns``: static, else the /tf samples interpolated (nearest
        within :data:`TF_WINDOW_NS` at the ends)."""
        s = self.static.get(child)
        if s is not None and s[0] == parent:
            return s[1]
        samples = self.dynamic.get((parent, child))
        if not samples:
            return None
        samples = sorted(samples, key=lambda x: x[0])
        ts = np.array([s[0] for s in samples], dtype=np.int64)
        t = int(ts[0]) if t_ns is None else int(t_ns)
        i = int(np.searchsorted(ts, t))
        if 0 < i < len(ts):
            return _interpolate(samples[i - 1], samples[i], t)
        j = 0 if i == 0 else len(ts) - 1
        return samples[j][1] if abs(int(ts[j]) - t) <= TF_WINDOW_NS else None

    def lookup(self, target: str, source: str, t_ns: int | None = None) -> np.ndarray | None:
        """Pose of frame ``source`` in frame ``target`` (4×4) at ``t_ns`` composed along the
        tree (edges walked either way), or None where no chain joins them."""
        target, source = target.lstrip("/"), source.lstrip("/")
        if target == source:
            return np.eye(4)
        adj: dict[str, set[tuple[str, bool]]] = {}
        pairs = {(p, c) for c, (p, _) in self.static.items()} | set(self.dynamic)
        for p, c in pairs:
            adj.setdefault(p, set()).add((c, True))
            adj.setdefault(c, set()).add((p, False))
        # breadth-first from target; T_target_frame accumulates along the way
        seen = {target: np.eye(4)}
        queue = [target]
        while queue:
            f = queue.pop(0)
            for g, forward in sorted(adj.get(f, ())):
                if g in seen:
                    continue
                T = self._edge_at(f, g, t_ns) if forward else self._edge_at(g, f, t_ns)
                if T is None:
                    continue
                seen[g] = seen[f] @ (T if forward else inv_T(T))
                if g == source:
                    return seen[g]
                queue.append(g)
        return None


def _interpolate(a: tuple[int, np.ndarray], b: tuple[int, np.ndarray], t: int) -> np.ndarray:
    """Between two stamped transforms: translation linear, rotation slerp."""
    from scipy.spatial.transform import Rotation, Slerp

    (ta, Ta), (tb, Tb) = a, b
    if tb == ta:
        return Tb
    w = (t - ta) / (tb - ta)
    R = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([Ta[:3, :3], Tb[:3, :3]])))([w])
    return make_T(R.as_matrix()[0], (1 - w) * Ta[:3, 3] + w * Tb[:3, 3])


def describe_edges(edges: Iterable[tuple[str, str, str]], limit: int = 12) -> str:
    """``base_link→camera_link (static), ...`` for messages."""
    e = list(edges)
    parts = [f"{p}→{c} ({k})" for p, c, k in e[:limit]]
    if len(e) > limit:
        parts.append(f"... {len(e) - limit} more")
    return ", ".join(parts) if parts else "none"
