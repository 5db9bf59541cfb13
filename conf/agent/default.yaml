# Closed-loop agent (lad_drive/agent): controller, history buffer, inference. Loaded by
# lad_drive.agent.config.load_agent_config(); other files in this folder are deltas merged on top of this one.
defaults:
  - schema     # lad_drive/schemas/agent.py: every key and type checked when composed
  - _self_

# LMDrive's control law with LAD-Drive's re-tuned turn gains (lad_drive/agent/pid.py).
controller:
  turn_pid: {k_p: 1.2, k_i: 0.8, k_d: 0.35, window: 40}   # LMDrive: 1.25, 0.75, 0.3
  speed_pid: {k_p: 5.0, k_i: 0.5, k_d: 1.0, window: 40}
  aim_waypoints: [0, 1]        # aim point = mean of these waypoints (between the first two)
  speed_waypoints: [0, 1]      # desired speed = ||wp_a - wp_b|| / waypoint_dt_s
  waypoint_dt_s: 0.5           # spacing of the predicted waypoints (s): desired speed = 2 * ||wp0 - wp1||
  max_throttle: 0.75
  clip_delta: 0.35             # the speed error fed to the speed PID is clipped to [0, clip_delta] m/s
  brake_speed: 0.1             # brake when the desired speed is below this (m/s)
  brake_ratio: 1.1             # ... or when speed / desired speed exceeds this
  brake_value: 1.0             # brake command while braking (LMDrive: the boolean as a float)
  brake_deadzone: 0.05         # brake commands below this become 0
  brake_cuts_throttle: 0.1     # brake commands above this force throttle 0
  steer_scale: 0.8             # final steer multiplier
  min_speed_for_steer: 0.01    # no steering while (nearly) stopped (m/s)
  initial_brake_ticks: 20      # full brake for the first ticks of a route (the history still fills)
  max_lateral_accel_mps2: null # null: LMDrive's law. A number caps the desired speed at sqrt(a / kappa), kappa the
                               # largest curvature of the planned path (car + waypoints): slower into sharp turns

# A LiDAR guard under the planner (lad_drive/agent/safety_brake.py; not in the paper): brake when returns taller than
# the road's kerbs stand in the selected trajectory's corridor within the braking distance. Never steers.
safety_brake:
  enabled: false
  half_width_m: 1.2            # corridor half width around the path (the car is 2 m wide)
  min_distance_m: 4.0          # braking distance = min_distance_m + headway_s * speed
  headway_s: 1.0
  min_height_m: 1.1            # returns counted from this height above the ground (the embedded kerbs are 1 m walls)
  max_height_m: 2.5            # ... up to this one (overhead structures do not stop the car)
  min_points: 3                # this many returns in the corridor stop the car
  sensor_height_m: 2.5         # the LiDAR's height above the ground (its clouds' origin; LMDrive's rig)
  sensor_x_m: 1.3              # the LiDAR's mount ahead of the vehicle origin (conf/sim/sensors.yaml)

# The same LiDAR corridor at kerb height, to choose the mode (docs/results.md §40; not in the paper): when the chosen
# trajectory's corridor holds returns of the road's edge walls within the braking distance (and the brake has no
# obstacle there), drive the most confident mode among those the selection allows whose corridor is clear.
kerb_avoidance:
  enabled: false
  half_width_m: 1.2            # the brake's corridor and braking distance
  min_distance_m: 4.0
  headway_s: 1.0
  min_height_m: 0.3            # above the ground's returns ...
  max_height_m: 1.1            # ... up to the kerbs' top (1 m walls) and below the brake's band
  min_points: 3
  sensor_height_m: 2.5
  sensor_x_m: 1.3

# History fed to the model: the same layout as training (lad_drive/agent/frame_buffer.py).
buffer:
  max_frames: null             # frames in the window; null = the checkpoint's training window (data.max_frames, 40 = 8 s at paper scale)
  frame_interval_s: 0.2        # spacing of committed frames (training: every 2nd 10 Hz frame)
  reset_on_instruction_change: true

# Inference.
inference:
  tick_s: 0.05                 # simulator tick when an observation carries no timestamp (CARLA: 20 Hz)
  seed: 0                      # diffusion noise seed; the closed loop derives one seed per route and logs it
  autocast_bf16: false         # bf16 autocast on CPU; measured slower than fp32 for the tiny model (benchmarks/agent_tick.py)
  cache_frame_queries: true    # run the Q-Former once per frame and keep its tokens in the buffer (exact: a frame's
                               # tokens depend only on it and the instruction); false recomputes the window every tick
  # Precision of the heads (backbone untouched), lad_drive/models/inference.py; benchmarks/decoder_latency.py
  # times every combination at paper size.
  head_dtype: float32          # float32 | bfloat16: per-frame matrix-vector work (action decoder, regression heads,
                               # the diffusion decoder's conditioning); bf16 pays off only with pack_weights
  decoder_dtype: float32       # float32 | bfloat16: the diffusion decoder's per-mode GEMMs (K anchors per frame)
  pack_weights: true           # keep Linear weights in oneDNN's blocked layout on CPU (no per-call reorder); no-op on GPU
  drivable_filter: null        # null: the checkpoint's model.drivable_head.filter_modes; true / false: drop (or keep)
                               # the modes its drivable-area grid calls off-road (an error without the head)
  drivable_threshold: null     # null: the checkpoint's model.drivable_head.threshold; else the road probability
                               # below which a waypoint's cell is off-road
  target_margin_m: null        # null: drive the most confident mode (the paper). A number m: the most confident of
                               # the modes whose path passes within m metres of the closest any mode comes to the
                               # route's target point (lad_drive/agent/mode_selection.py; docs/results.md §35)
  device: auto                 # auto | cpu | cuda
  num_threads: 0               # torch CPU threads (0 = leave torch's default)

# Closed-loop runs (lad_drive/eval/closed_loop.py).
closed_loop:
  suite: tiny
  max_ticks: null              # hard cap per route (null = until the world ends the route)
  bev_every: 2                 # with --gif: draw every n-th tick
  bev_range_m: [-8.0, 32.0, -20.0, 20.0]   # BEV window in the ego frame: x_min, x_max, y_min, y_max (m)
  gif_speedup: 1.0            # GIF playback speed relative to simulation time

# Sensor preprocessing (lad_drive/agent/preprocess.py uses lad_drive.data.sensors, the packer's functions).
preprocess:
  cameras: null                # pack-time camera sizes; null = the ones recorded in the checkpoint's config
  lidar_ego_half_extent_m: null  # null = the checkpoint's, else the packer's default (LMDrive: 1.2 m)

# A checkpoint must match this agent (lad_drive/agent/compatibility.py); null = accept any.
expect:
  model_name: null             # e.g. lad_drive_tiny
