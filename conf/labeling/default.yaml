# Meta-action labels from the expert trajectory (data_tools/labeling.py explains each rule).
turn_horizon_m: 20.0              # look-ahead distance for the turn / straight-through-junction test
lane_change_horizon_m: 40.0       # look-ahead distance for the lane-change test (covers a whole change)
max_horizon_frames: 100           # never look further than 10 s ahead (standing vehicles)
min_distance_m: 2.0               # less travel within the horizon -> label -1 (unknown, masked)
turn_heading_deg: 30.0            # |heading change| for LEFT / RIGHT (only when the window touches a junction)
lane_change_offset_m: 1.5         # sideways displacement for CHANGELANELEFT / CHANGELANERIGHT
lane_change_max_heading_deg: 8.0  # ... while the heading has returned to within this angle
# Longitudinal labels (ablation head): compare the speed now with the speed 25 frames (2.5 s) ahead.
longitudinal_horizon_frames: 25
stop_speed_mps: 0.5               # future speed below this -> STOP
accelerate_delta_mps: 1.0         # speed gain of at least this -> ACCELERATE
decelerate_delta_mps: 1.0         # speed loss of at least this -> DECELERATE (otherwise KEEP)
