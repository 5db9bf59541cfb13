# The privileged expert that drives the data routes (LMDrive AutoPilot-like targets and gains).
target_speed_mps: 6.5         # LMDrive AutoPilot cruise speed
turn_speed_mps: 4.0           # speed in junctions and roundabouts (AutoPilot's slow speed)
junction_slow_decel_mps2: 1.5 # slow down for a junction from its braking distance at this deceleration
junction_slow_margin_m: 5.0   # ... plus this margin
lookahead_base_m: 2.5         # pure-pursuit lookahead = base + gain * speed
lookahead_gain_s: 0.35
steer_gain: 1.0               # steer = gain * pure-pursuit wheel angle / max steer angle
speed_pid: {kp: 0.6, ki: 0.05, kd: 0.0, window: 40}
max_throttle: 0.75
brake_gain: 0.5               # brake = gain * (speed - desired) when too fast by more than brake_margin
brake_margin_mps: 0.6
follow_time_gap_s: 1.5        # keep this time gap to a lead vehicle on the route
follow_min_gap_m: 6.0
follow_decel_mps2: 4.0        # closing speed to a lead vehicle is limited by stopping at this deceleration
lead_lateral_tolerance_m: 2.0 # a vehicle this close to the route polyline is on our path
hazard_horizon_s: 3.0         # crossing vehicles predicted this far ahead
hazard_radius_m: 3.2          # predicted centres closer than this are a conflict
hazard_time_step_s: 0.25      # prediction step
hazard_min_speed_mps: 2.0     # our own prediction assumes at least this speed (so we do not pull out when stopped)
hazard_scan_m: 35.0
notice_min_gap_frames: 40     # at most one "vehicle braking" notice per this many frames
light_stop_margin_m: 1.5       # stop this far before the stop line
light_stop_decel_mps2: 3.0     # comfortable deceleration toward a red light; a yellow too close to stop is passed
