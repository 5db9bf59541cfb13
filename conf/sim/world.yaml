# Road geometry, physics, traffic and the infraction rules of the embedded world.
physics_dt_s: 0.05            # integration step (CARLA's leaderboard runs at 20 Hz)
substeps_per_tick: 2          # physics steps per world tick / recorded frame -> 0.1 s = LMDrive's 10 Hz
road:
  lane_width_m: 3.5
  approach_length_m: 12.0     # straight lane from a module's entry to its junction
  arm_length_m: 30.0          # outgoing arm after a junction (the route continues from its end)
  junction_half_size_m: 9.0   # half size of the intersection box
  junction_fillet_m: 1.5      # the paved junction area reaches this far beyond the box (kerb radii)
  roundabout_radius_m: 16.0   # ring lane centre radius
  roundabout_entry_radius_m: 10.0
  roundabout_flare_m: 1.0     # entry and exit lanes are this much wider than a lane
  lane_change_length_m: 24.0  # longitudinal length of one lane change of the route
  oncoming_lanes: 1           # lanes in the other direction on straight pieces
  speed_limit_mps: 10.0
  sample_spacing_m: 1.0       # polyline sampling of lanes for rendering, LiDAR and route progress
  end_extension_m: 12.0       # roads are drawn on this far past their dead ends (route start, arm ends)
ego:
  length_m: 4.9               # Lincoln MKZ-like box (CARLA's LMDrive ego)
  width_m: 2.1
  height_m: 1.5
  max_steer_angle_deg: 70.0   # steer = 1 -> this front-wheel angle (CARLA's vehicle.lincoln.mkz max_steer_angle)
  max_accel_mps2: 3.5         # throttle = 1 -> this acceleration (before drag)
  max_brake_decel_mps2: 8.0   # brake = 1 -> this deceleration
  drag_per_s: 0.05            # speed-proportional resistance (coasting slows down)
  max_speed_mps: 20.0
  initial_speed_mps: 0.0
traffic:
  spawn_spacing_m: 28.0       # mean gap between spawned vehicles, divided by the route's traffic density
  min_gap_to_ego_m: 14.0      # no vehicle spawns closer than this to the ego start
  speed_range_mps: [4.0, 8.0]
  despawn_distance_m: 120.0   # vehicles farther than this from the ego are removed
  lane_drop_despawn_m: 12.0   # vehicles leave a dropped lane this far before its end (no merging logic)
  stuck_despawn_s: 10.0       # IDM has no junction logic; vehicles standing this long (gridlock) are removed
  dead_end_overrun_m: 5.0     # vehicles are removed this far past the end of a lane that leads nowhere
  off_lane_widths: 2.0        # ... or when this many lane widths away from their lane
  max_vehicles: 24
  lane_changes: true          # MOBIL lane changes of the IDM vehicles
  length_m: 4.6
  width_m: 1.9
  height_m: 1.6
infractions:
  offroad_max_m: 30.0         # route deviation ends the route (LB1.0 InRouteTest)
  timeout_s_per_m: 0.8        # LB1.0 route timeout: 0.8 s per metre + 5 s of game time
  timeout_offset_s: 5.0
  blocked_speed_mps: 0.1
  blocked_time_s: 40.0        # LB1.0 uses 180 s; the embedded routes are short
  collision_cooldown_s: 5.0   # a second contact with the same object within this time is the same collision
  layout_margin_m: 0.4        # an ego corner this far beyond the road edge is a layout collision
  completion_threshold_pct: 99.0
  route_search_window_m: 25.0 # route progress is searched this far around the last progress
  lane_tolerance_m: 0.3       # slack on the lane half-width for the outside-route-lanes check
  max_route_time_factor: 1.0  # multiplies the timeout (debugging slow agents)
traffic_lights:               # signalised 4-way intersections (suites.traffic_light_prob)
  green_s: 9.0
  yellow_s: 3.0
  affect_distance_m: 40.0     # a light this close ahead on the route is the "affected" light (measurements)
  pole_offset_m: 1.2          # the pole stands this far right of the lane edge, at the stop line
  pole_height_m: 2.6
  head_height_m: 1.0
route_nodes:                  # sparse route nodes, like LMDrive's RoutePlanner(7.5, 25)
  spacing_m: 25.0             # at most this far apart (plus every junction entry and exit)
  min_distance_m: 7.5         # the target point is the first node farther ahead than this
  future_waypoints: 50        # planned-route points saved per frame (1 per sample_spacing_m)
actors_radius_m: 50.0         # actors_data lists the vehicles within this distance of the ego
max_ticks_factor: 1.5         # hard stop for the recorder: factor x (timeout / tick length)
map_raster:
  px_per_m: 4.0               # BEV raster used by the cameras and the on-road checks
  margin_m: 40.0
