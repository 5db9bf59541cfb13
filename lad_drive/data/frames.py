"""Coordinate frames: every conversion between CARLA/LMDrive conventions and the project ego frame.

Project ego frame (used everywhere after ingest): **x forward, y left, z up, metres; yaw counter-clockwise
positive** (radians). See ``docs/coordinates.md`` for the derivations; this module is the only place that
knows about the other frames, and the embedded world writes its data through the inverse functions here, so
real and embedded data go through exactly the same conversion.

Frames handled:

* CARLA world: x, y, z with y pointing to the *right* of x seen from above (left-handed, Unreal); yaw in
  degrees or radians, positive clockwise seen from above.
* LMDrive GNSS metres: (gps_x, gps_y) ≈ (north, east) = (-y_world, x_world); compass θ clockwise from north,
  the heading direction in (gps_x, gps_y) is (cos θ, sin θ).
* LMDrive ego frame (the upstream waypoint frame): forward = -y, right = +x.
* LMDrive raw LiDAR: sensor mounted at yaw -90°, points in the sensor's Unreal frame, so x_s = vehicle
  left, y_s = vehicle forward. LMDrive's ``rotate_lidar(points, -90)`` maps it to (forward, right).
"""

from __future__ import annotations

import math

import numpy as np

ArrayLike = np.ndarray | float


def wrap_angle(angle: ArrayLike) -> ArrayLike:
    """Wrap radians to (-pi, pi]."""
    wrapped = np.mod(np.asarray(angle, dtype=np.float64) + np.pi, 2.0 * np.pi) - np.pi
    wrapped = np.where(wrapped <= -np.pi, wrapped + 2.0 * np.pi, wrapped)
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


# --- CARLA world <-> LMDrive GNSS -------------------------------------------------------------------------


def carla_world_to_gps(x_world: ArrayLike, y_world: ArrayLike) -> tuple[ArrayLike, ArrayLike]:
    """CARLA world (x, y) -> LMDrive (gps_x, gps_y) = (north, east) = (-y_world, x_world)."""
    return -np.asarray(y_world, dtype=np.float64), np.asarray(x_world, dtype=np.float64)


def gps_to_carla_world(gps_x: ArrayLike, gps_y: ArrayLike) -> tuple[ArrayLike, ArrayLike]:
    """Inverse of :func:`carla_world_to_gps`."""
    return np.asarray(gps_y, dtype=np.float64), -np.asarray(gps_x, dtype=np.float64)


def carla_yaw_to_compass(yaw_rad: ArrayLike) -> ArrayLike:
    """CARLA yaw (radians, clockwise from +x_world = east) -> LMDrive compass θ (clockwise from north)."""
    return wrap_angle(np.asarray(yaw_rad, dtype=np.float64) + np.pi / 2.0)


def compass_to_carla_yaw(theta: ArrayLike) -> ArrayLike:
    """Inverse of :func:`carla_yaw_to_compass`."""
    return wrap_angle(np.asarray(theta, dtype=np.float64) - np.pi / 2.0)


def compass_to_yaw(theta: ArrayLike) -> ArrayLike:
    """LMDrive compass (clockwise) -> a counter-clockwise-positive yaw (radians, same zero at north)."""
    return wrap_angle(-np.asarray(theta, dtype=np.float64))


def grid_centres(lo, hi, cells: int) -> np.ndarray:
    """[cells, cells, 2] ego-frame centres (x, y) of a grid over ``lo`` … ``hi`` (metres): row i = x forward from
    ``lo[0]``, column j = y left from ``lo[1]`` — the layout of the BEV targets and of ``road_bev``."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    size = (hi - lo) / int(cells)
    index = np.stack(np.meshgrid(np.arange(cells), np.arange(cells), indexing="ij"), axis=-1)
    return lo + (index + 0.5) * size


def grid_cells(xy: np.ndarray, lo, hi, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """(int64 [..., 2] (row, column) of the cell under each ego-frame point ``xy`` [..., 2] of the grid of
    :func:`grid_centres`, bool [...] whether it lies inside the grid); outside points get an out-of-range index."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    index = np.floor((np.asarray(xy, np.float64) - lo) / ((hi - lo) / int(cells))).astype(np.int64)
    return index, np.all((index >= 0) & (index < int(cells)), axis=-1)


# --- GNSS positions -> project ego frame ------------------------------------------------------------------


def gps_to_ego(points_gps: np.ndarray, origin_gps: np.ndarray, theta: float) -> np.ndarray:
    """Express GNSS points (..., 2) in the ego frame of a vehicle at ``origin_gps`` with compass ``theta``.

    With d = p - origin and heading h = (cos θ, sin θ): x_fwd = d·h, y_left = sin θ·dx - cos θ·dy.
    """
    d = np.asarray(points_gps, dtype=np.float64) - np.asarray(origin_gps, dtype=np.float64)
    c, s = math.cos(theta), math.sin(theta)
    x_fwd = c * d[..., 0] + s * d[..., 1]
    y_left = s * d[..., 0] - c * d[..., 1]
    return np.stack([x_fwd, y_left], axis=-1)


def ego_to_gps(points_ego: np.ndarray, origin_gps: np.ndarray, theta: float) -> np.ndarray:
    """Inverse of :func:`gps_to_ego`."""
    p = np.asarray(points_ego, dtype=np.float64)
    c, s = math.cos(theta), math.sin(theta)
    dx = c * p[..., 0] + s * p[..., 1]
    dy = s * p[..., 0] - c * p[..., 1]
    return np.stack([dx, dy], axis=-1) + np.asarray(origin_gps, dtype=np.float64)


def relative_yaw(theta: ArrayLike, theta_ref: ArrayLike) -> ArrayLike:
    """Yaw change from compass ``theta_ref`` to ``theta`` in the ego convention (left turn positive)."""
    return wrap_angle(-(np.asarray(theta, dtype=np.float64) - np.asarray(theta_ref, dtype=np.float64)))


# --- LMDrive ego frame <-> project ego frame ----------------------------------------------------------------


def lmdrive_ego_to_ego(points: np.ndarray) -> np.ndarray:
    """LMDrive waypoint frame (forward = -y, right = +x) -> project ego frame (x forward, y left)."""
    p = np.asarray(points)
    return np.stack([-p[..., 1], -p[..., 0]], axis=-1)


def ego_to_lmdrive_ego(points: np.ndarray) -> np.ndarray:
    """Inverse of :func:`lmdrive_ego_to_ego` (the map is an involution)."""
    return lmdrive_ego_to_ego(points)


# --- LiDAR -------------------------------------------------------------------------------------------------


def lmdrive_lidar_to_ego(points: np.ndarray) -> np.ndarray:
    """Raw LMDrive LiDAR (N, 4) in the yaw -90° sensor frame -> ego axes (x fwd, y left, z up), same origin.

    The sensor's x axis points to the vehicle's left and its y axis forward, so the map is a swap of x and y.
    Intensity (column 3) and z are unchanged.
    """
    p = np.asarray(points)
    out = p.copy()
    out[..., 0] = p[..., 1]
    out[..., 1] = p[..., 0]
    return out


def ego_to_lmdrive_lidar(points: np.ndarray) -> np.ndarray:
    """Inverse of :func:`lmdrive_lidar_to_ego` (a swap is an involution)."""
    return lmdrive_lidar_to_ego(points)


def ego_lidar_to_memfuser(points: np.ndarray) -> np.ndarray:
    """Ego-frame points -> the frame LMDrive's encoder consumes after ``rotate_lidar(-90)``: (forward, right)."""
    p = np.asarray(points)
    out = p.copy()
    out[..., 1] = -p[..., 1]
    return out
