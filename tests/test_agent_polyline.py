"""One projection onto the car's path (lad_drive/agent/polyline.py), shared by the target-point selection and the
LiDAR safety brake. Contract: for each point, the distance along the polyline (car, then waypoints) to its nearest
point on it and the distance across to it; repeated waypoints (a stopped car's plan) change nothing."""

from __future__ import annotations

import numpy as np

from lad_drive.agent.polyline import car_path, project


def test_points_are_measured_along_and_across_the_path_from_the_car():
    path = car_path([[4.0, 0.0], [4.0, 0.0], [4.0, 3.0]])  # 4 m ahead (a repeated waypoint), then 3 m left
    np.testing.assert_array_equal(path[0], [0.0, 0.0])
    along, across = project([[2.0, 1.0], [5.0, 2.0], [-1.0, 0.0], [4.0, 5.0]], path)
    np.testing.assert_allclose(along, [2.0, 6.0, 0.0, 7.0])
    np.testing.assert_allclose(across, [1.0, 1.0, 1.0, 2.0])  # beyond either end: the distance to that end
