# Meta-action labels from the expert trajectory (data_tools/labeling.py explains each rule).
# Distances are arc lengths along the driven path (metres); angles in degrees.
turn_horizon_m: 20.0              # planning horizon: a manoeuvre starting this far ahead labels the frame (2.5 s x 8 m/s)
max_horizon_frames: 100           # never look further than 100 frames (10 s) ahead or back (standing vehicles)
min_distance_m: 2.0               # less travel within the turn horizon -> label -1 (unknown, masked)
turn_heading_deg: 30.0            # |net heading change| across a junction passage for LEFT / RIGHT (else STRAIGHT)
junction_merge_gap_m: 3.0         # junction runs closer than this are one passage (CARLA's is_junction flickers)
junction_exit_m: 0.0              # a junction's manoeuvre still labels this far past its exit
# Lane changes: unsettled stretches of the path (heading turning) that end parallel to where they started and
# displaced sideways by about half a lane or more. Checked against the embedded world's route plan
# (`lad-data label` prints the per-class agreement; docs/data.md).
lane_width_m: 3.5                 # lane width of CARLA towns and of the embedded world (sim world.road.lane_width_m)
lane_change_offset_fraction: 0.5  # sideways displacement across the stretch >= this share of a lane width (1.75 m)
lane_change_offset_m: null        # explicit displacement threshold in metres; null = the fraction above
lane_change_max_heading_deg: 8.0  # net heading change between the stretch ends (a turn changes more; gentle road curves pass)
lane_change_settle_m: 5.0         # heading change over this distance centred on a frame ...
lane_change_settle_deg: 3.0       # ... above this angle: the frame is unsettled (inside a manoeuvre or a curve)
lane_change_merge_m: 13.0         # unsettled runs closer than this are one stretch (a change's straight middle, ~10 m)
lane_change_outside_junctions: true  # a stretch touching a junction (is_junction) is never a lane change
# Longitudinal labels (ablation head): compare the speed now with the speed 25 frames (2.5 s) ahead.
longitudinal_horizon_frames: 25
stop_speed_mps: 0.5               # future speed below this -> STOP
accelerate_delta_mps: 1.0         # speed gain of at least this -> ACCELERATE
decelerate_delta_mps: 1.0         # speed loss of at least this -> DECELERATE (otherwise KEEP)
