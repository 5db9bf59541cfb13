# CARLA leaderboard-1.0 (LangAuto) delta over default.yaml, used by lad_drive/agent/carla_adapter.py.
# The leaderboard passes this file (or a copy with your changes) as --agent-config.
inference:
  tick_s: 0.05                 # CARLA leaderboard runs at 20 Hz (the adapter uses the game timestamp anyway)

carla:
  checkpoint: ${oc.env:LAD_AGENT_CKPT,null}   # Lightning checkpoint of a trained LAD-Drive model
  gps_scale: [111324.60662786, 111319.490945]  # (lat, lon) degrees -> LMDrive GNSS metres (gps_x, gps_y)
  camera_input_size: [800, 600]  # (width, height) every view is resized to: the size the training data was recorded at
  lidar_columns: 4               # x, y, z, intensity of CARLA's ray_cast LiDAR
  # LMDrive's evaluation rig: mounts in the vehicle frame (x forward, y right, z up, metres; yaw degrees).
  sensors:
    - {type: sensor.camera.rgb, id: rgb_front, x: 1.3, y: 0.0, z: 2.3, roll: 0.0, pitch: 0.0, yaw: 0.0, width: 1200, height: 900, fov: 100}
    - {type: sensor.camera.rgb, id: rgb_left, x: 1.3, y: 0.0, z: 2.3, roll: 0.0, pitch: 0.0, yaw: -60.0, width: 400, height: 300, fov: 100}
    - {type: sensor.camera.rgb, id: rgb_right, x: 1.3, y: 0.0, z: 2.3, roll: 0.0, pitch: 0.0, yaw: 60.0, width: 400, height: 300, fov: 100}
    - {type: sensor.camera.rgb, id: rgb_rear, x: -1.3, y: 0.0, z: 2.3, roll: 0.0, pitch: 0.0, yaw: 180.0, width: 400, height: 300, fov: 100}
    - {type: sensor.lidar.ray_cast, id: lidar, x: 1.3, y: 0.0, z: 2.5, roll: 0.0, pitch: 0.0, yaw: -90.0}
    - {type: sensor.other.imu, id: imu, x: 0.0, y: 0.0, z: 0.0, roll: 0.0, pitch: 0.0, yaw: 0.0, sensor_tick: 0.05}
    - {type: sensor.other.gnss, id: gps, x: 0.0, y: 0.0, z: 0.0, roll: 0.0, pitch: 0.0, yaw: 0.0, sensor_tick: 0.01}
    - {type: sensor.speedometer, id: speed, reading_frequency: 20}
  camera_ids: {front: rgb_front, left: rgb_left, right: rgb_right, rear: rgb_rear}
  # Target point along the leaderboard's global plan (LMDrive's RoutePlanner(7.5, 25.0) behaviour).
  route_planner: {min_distance_m: 7.5, max_distance_m: 25.0}
  # Navigation instructions from the global plan's RoadOptions (LMDrive ids, lad_drive/resources/instructions.json).
  instructions:
    announce_distance_m: 30.0    # a manoeuvre is announced this far before its first route point
    seed: 0                      # paraphrase choice (one draw per instruction segment)
    ids: {LEFT: 4, RIGHT: 5, STRAIGHT: 6, LANEFOLLOW: 38, CHANGELANELEFT: 34, CHANGELANERIGHT: 35}
