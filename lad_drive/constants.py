"""Project-wide conventions shared by data tools, model, training and agent.

Everything here is a *convention*, not a tunable: changing it breaks checkpoints and shards.
Tunables live in ``conf/``.
"""

from __future__ import annotations

# Lateral meta-actions. Index order = CARLA RoadOption - 1 = the upstream checkpoint's head order.
LATERAL_ACTIONS: tuple[str, ...] = (
    "LEFT",
    "RIGHT",
    "STRAIGHT",
    "LANEFOLLOW",
    "CHANGELANELEFT",
    "CHANGELANERIGHT",
)
NUM_LATERAL_ACTIONS = len(LATERAL_ACTIONS)
LATERAL_ACTION_INDEX: dict[str, int] = {name: i for i, name in enumerate(LATERAL_ACTIONS)}
# Short labels used in plots (paper Fig. 4 order of the legend is free; the index order above is not).
LATERAL_ACTION_SHORT: tuple[str, ...] = ("L", "R", "S", "LF", "CLL", "CLR")

# Optional longitudinal meta-actions (ablation row 7).
LONGITUDINAL_ACTIONS: tuple[str, ...] = ("ACCELERATE", "DECELERATE", "KEEP", "STOP")
NUM_LONGITUDINAL_ACTIONS = len(LONGITUDINAL_ACTIONS)

# CARLA RoadOption values as stored in LMDrive measurements (``command`` / ``gt_command``).
ROAD_OPTION_VOID = -1


def road_option_to_lateral_action(road_option: int) -> int:
    """Map a CARLA RoadOption (1..6) to the lateral action index (0..5); VOID/unknown -> -1 (to be masked)."""
    if 1 <= int(road_option) <= NUM_LATERAL_ACTIONS:
        return int(road_option) - 1
    return -1


# Temporal layout of the supervision (LMDrive data is saved at 10 Hz).
SOURCE_FRAME_RATE_HZ = 10.0
NUM_WAYPOINTS = 5  # future positions per frame
WAYPOINT_FRAME_OFFSETS: tuple[int, ...] = (5, 10, 15, 20, 25)  # source frames ahead: 0.5 s spacing, 2.5 s horizon
WAYPOINT_DT_S = 0.5
CLIP_FRAME_INTERVAL = 2  # source frames between clip frames (0.2 s)
MAX_CLIP_FRAMES = 40  # at most 40 clip frames = 8 s
# Arc lengths (m) along the planned route, from the car's place on it, of the lane-layout points (route_ahead.npy).
ROUTE_AHEAD_M: tuple[float, ...] = (0.0, 5.0, 10.0, 15.0, 20.0)
# The drivable-area grid around the car (road_bev.npy, recorded by the embedded world): ROAD_BEV_CELLS² cells of
# 1 m in the ego frame; row i covers x (forward) from ROAD_BEV_LO[0], column j covers y (left) from ROAD_BEV_LO[1].
ROAD_BEV_LO: tuple[float, float] = (-8.0, -16.0)
ROAD_BEV_HI: tuple[float, float] = (24.0, 16.0)
ROAD_BEV_CELLS = 32

# Camera views of the LMDrive rig, in the order the vision encoder consumes them.
CAMERA_VIEWS: tuple[str, ...] = ("front", "left", "right", "rear", "center")

# ImageNet normalisation used by the LMDrive encoder.
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

# Infraction lists of a CARLA leaderboard-1.0 route record, in the order of the results file's values/labels.
# The embedded world emits exactly these keys, and the scoring reads them.
LB1_INFRACTION_KEYS: tuple[str, ...] = (
    "collisions_pedestrian",
    "collisions_vehicle",
    "collisions_layout",
    "red_light",
    "stop_infraction",
    "outside_route_lanes",
    "route_dev",
    "route_timeout",
    "vehicle_blocked",
)
