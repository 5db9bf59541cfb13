# Meta-action labels from the expert trajectory (data_tools/labeling.py explains each rule).
# Distances are arc lengths along the driven path (metres); angles in degrees.
turn_horizon_m: 20.0              # look-ahead distance for the turn / straight-through-junction test
max_horizon_frames: 100           # never look further than 100 frames (10 s) ahead or back (standing vehicles)
min_distance_m: 2.0               # less travel within the turn horizon -> label -1 (unknown, masked)
turn_heading_deg: 30.0            # |heading change| for LEFT / RIGHT (only when the window touches a junction)
# Lane changes: the path from `lane_change_behind_m` back to `lane_change_ahead_m` ahead must end parallel to
# where it started (on settled road) and be displaced sideways by about half a lane or more; part of that
# displacement must still lie ahead. Tuned on `lad-data synth` routes (gt_command marks the ~24 m change).
lane_width_m: 3.5                 # lane width of CARLA towns and of the embedded world (sim world.road.lane_width_m)
lane_change_ahead_m: 25.0         # look-ahead (m): frames up to ~12 m before a change already see half of it
lane_change_behind_m: 25.0        # look-back (m): frames late in a change still see all of it (changes ~24-30 m)
lane_change_offset_fraction: 0.5  # sideways displacement over the window >= this share of a lane width (1.75 m)
lane_change_offset_m: null        # explicit displacement threshold in metres; null = the fraction above
lane_change_remaining_fraction: 0.03  # ... with >= this share of a lane (0.1 m) still ahead (manoeuvre not over)
lane_change_max_heading_deg: 8.0  # net heading change between the window ends (a turn changes more; gentle road curves pass)
lane_change_settle_m: 5.0         # each window end is compared with the heading this far further out ...
lane_change_settle_deg: 3.0       # ... and must be within this angle of it (not inside another manoeuvre)
lane_change_outside_junctions: true  # a window touching a junction (is_junction) is never a lane change
# Longitudinal labels (ablation head): compare the speed now with the speed 25 frames (2.5 s) ahead.
longitudinal_horizon_frames: 25
stop_speed_mps: 0.5               # future speed below this -> STOP
accelerate_delta_mps: 1.0         # speed gain of at least this -> ACCELERATE
decelerate_delta_mps: 1.0         # speed loss of at least this -> DECELERATE (otherwise KEEP)
