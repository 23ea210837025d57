"""
RViz markers of the planner's state: free-space outline, goals with their visit index, tour.

:func:`build_markers` returns one self-contained ``visualization_msgs/msg/MarkerArray``: it
starts with a ``DELETEALL`` marker, so publishing it latched (transient_local, depth 1) on
``~/markers`` gives a late RViz exactly the current picture. Namespaces (each can be toggled in
RViz's MarkerArray display):

- ``boundary``: the outer ring(s) of the free space as closed ``LINE_STRIP``s (one per ring);
- ``obstacles``: the obstacle rings (holes of the free space), closed ``LINE_STRIP``s;
- ``goals``: one ``SPHERE`` per goal of the last answered request (goal 0, the start, larger);
- ``goal_index``: a ``TEXT_VIEW_FACING`` above each goal with its position in the visiting order;
- ``tour``: the collision-free tour path as a ``LINE_STRIP``.

A fleet's picture (``robots``: a ``plan_fleet`` answer) gives each robot its own colour
(:func:`robot_color`): in ``tour`` one ``LINE_STRIP`` per robot (id = the robot's index), in
``goals`` each goal in the colour of the robot that visits it (unvisited ones grey), in
``goal_index`` ``r:k`` (robot r's k-th goal, 1-based), and in ``starts`` a larger ``CUBE`` at
each robot's start.

Sizes scale with the map (``scale`` = the map's bounding-box size).
"""

from __future__ import annotations

import colorsys
from typing import Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
import numpy as np
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from .messages import make_header

BOUNDARY_COLOR = (0.1, 0.1, 0.1, 1.0)
OBSTACLE_COLOR = (0.8, 0.2, 0.1, 1.0)
GOAL_COLOR = (0.1, 0.4, 0.9, 1.0)
START_COLOR = (0.1, 0.7, 0.2, 1.0)
TEXT_COLOR = (1.0, 1.0, 1.0, 1.0)
TOUR_COLOR = (0.95, 0.6, 0.0, 1.0)
SKIPPED_COLOR = (0.5, 0.5, 0.5, 1.0)
#: Hue step between consecutive robots (the golden ratio: neighbours differ, colours spread).
ROBOT_HUE_STEP = 0.618033988749895


def robot_color(robot: int) -> tuple[float, float, float, float]:
    """
    Return the RGBA colour of robot ``robot`` of a fleet (distinct from its neighbours').

    It is stable.
    """
    r, g, b = colorsys.hsv_to_rgb((0.08 + robot * ROBOT_HUE_STEP) % 1.0, 0.85, 0.9)
    return (r, g, b, 1.0)


def _color(rgba: Sequence[float]) -> ColorRGBA:
    return ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def _points(xy, z: float = 0.0, close: bool = False) -> list[Point]:
    arr = np.asarray(xy, dtype=float).reshape(-1, 2)
    if close and len(arr):
        arr = np.vstack([arr, arr[:1]])
    return [Point(x=float(x), y=float(y), z=z) for x, y in arr]


def _marker(header, ns: str, ident: int, kind: int, color, scale: float) -> Marker:
    marker = Marker(header=header, ns=ns, id=ident, type=kind, action=Marker.ADD)
    marker.pose.orientation.w = 1.0
    marker.scale.x = marker.scale.y = marker.scale.z = float(scale)
    marker.color = _color(color)
    marker.frame_locked = False
    return marker


def build_markers(frame_id: str, stamp: Time | None = None, *,
                  boundaries: Sequence = (), obstacles: Sequence = (),
                  goals=None, order: Sequence[int] | None = None, tour_path=None,
                  robots: Sequence[tuple[Sequence[int], object, object]] | None = None,
                  scale: float | None = None) -> MarkerArray:
    """
    Build the complete marker picture (see the module docstring).

    Parameters
    ----------
    frame_id, stamp:
        Header of every marker (the map frame).
    boundaries, obstacles:
        Outer rings and obstacle rings of the free space, each (k, 2), unclosed.
    goals:
        (n, 2) goals of the last answered request (as used, i.e. snapped), or None.
    order:
        The visiting order (indices into ``goals``); the text of goal ``order[k]`` is ``k``.
    tour_path:
        (k, 2) collision-free tour polyline, or None.
    robots:
        A fleet's tours instead of ``order`` and ``tour_path``: per robot ``(order, path,
        start)`` (its goals in visiting order, its (p, 2) path, its (2,) start).
    scale:
        Size of the map (m) the marker sizes derive from; default from the rings' extent.

    """
    header = make_header(frame_id, stamp)
    rings = [np.asarray(r, dtype=float).reshape(-1, 2) for r in (*boundaries, *obstacles)]
    if scale is None:
        pts = np.vstack(rings) if rings else np.zeros((1, 2))
        scale = float(max(np.ptp(pts, axis=0).max(), 1.0))
    line = float(np.clip(0.003 * scale, 0.01, 1.0))
    sphere = float(np.clip(0.012 * scale, 0.05, 3.0))

    wipe = Marker(header=header, action=Marker.DELETEALL)
    markers = [wipe]
    for ns, group, color in (('boundary', boundaries, BOUNDARY_COLOR),
                             ('obstacles', obstacles, OBSTACLE_COLOR)):
        for k, ring in enumerate(group):
            m = _marker(header, ns, k, Marker.LINE_STRIP, color, line)
            m.points = _points(ring, close=True)
            markers.append(m)
    if robots is not None:
        markers += _fleet_markers(header, goals, robots, line, sphere)
        return MarkerArray(markers=markers)
    if goals is not None and len(goals):
        xy = np.asarray(goals, dtype=float).reshape(-1, 2)
        rank = np.full(len(xy), -1)
        if order is not None:
            rank[np.asarray(order, dtype=int)] = np.arange(len(order))
        for i, (x, y) in enumerate(xy):
            start = rank[i] == 0
            m = _marker(header, 'goals', i, Marker.SPHERE, START_COLOR if start else GOAL_COLOR,
                        sphere * (1.5 if start else 1.0))
            m.pose.position = Point(x=float(x), y=float(y), z=0.0)
            markers.append(m)
            t = _marker(header, 'goal_index', i, Marker.TEXT_VIEW_FACING, TEXT_COLOR,
                        1.5 * sphere)
            t.pose.position = Point(x=float(x), y=float(y), z=1.5 * sphere)
            t.text = str(int(rank[i])) if rank[i] >= 0 else f'g{i}'
            markers.append(t)
    if tour_path is not None and len(tour_path) > 1:
        m = _marker(header, 'tour', 0, Marker.LINE_STRIP, TOUR_COLOR, 1.5 * line)
        m.points = _points(tour_path, z=0.01)
        markers.append(m)
    return MarkerArray(markers=markers)


def _fleet_markers(header, goals, robots: Sequence, line: float, sphere: float) -> list[Marker]:
    """Return the goals, labels, starts and paths of a fleet's markers, one colour per robot."""
    xy = np.asarray(goals if goals is not None else [], dtype=float).reshape(-1, 2)
    owner = np.full(len(xy), -1)
    rank = np.zeros(len(xy), dtype=int)
    for r, (order, _, _) in enumerate(robots):
        idx = np.asarray(order, dtype=int)
        owner[idx] = r
        rank[idx] = np.arange(1, len(idx) + 1)
    markers = []
    for i, (x, y) in enumerate(xy):
        color = robot_color(owner[i]) if owner[i] >= 0 else SKIPPED_COLOR
        m = _marker(header, 'goals', i, Marker.SPHERE, color, sphere)
        m.pose.position = Point(x=float(x), y=float(y), z=0.0)
        markers.append(m)
        t = _marker(header, 'goal_index', i, Marker.TEXT_VIEW_FACING, TEXT_COLOR, 1.5 * sphere)
        t.pose.position = Point(x=float(x), y=float(y), z=1.5 * sphere)
        t.text = f'{owner[i]}:{rank[i]}' if owner[i] >= 0 else f'g{i}'
        markers.append(t)
    for r, (_, path, start) in enumerate(robots):
        cube = _marker(header, 'starts', r, Marker.CUBE, robot_color(r), 1.8 * sphere)
        cube.pose.position = Point(x=float(start[0]), y=float(start[1]), z=0.0)
        markers.append(cube)
        if path is not None and len(path) > 1:
            m = _marker(header, 'tour', r, Marker.LINE_STRIP, robot_color(r), 1.5 * line)
            m.points = _points(path, z=0.01)
            markers.append(m)
    return markers
