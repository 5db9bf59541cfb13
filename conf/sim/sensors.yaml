# LMDrive's sensor rig rendered from the world state (mounts in the vehicle frame: x forward, y right, z up, metres).
cameras:
  width: 200                  # per view; LMDrive records 800x600 (rgb_full is then 800x2400)
  height: 150
  fov_deg: 100.0
  max_distance_m: 80.0        # ground farther than this fades into the horizon colour
  jpeg_quality: 90
  views:
    front: {x: 1.3, y: 0.0, z: 2.3, yaw_deg: 0.0}
    left: {x: 1.3, y: 0.0, z: 2.3, yaw_deg: -60.0}
    right: {x: 1.3, y: 0.0, z: 2.3, yaw_deg: 60.0}
    rear: {x: -1.3, y: 0.0, z: 2.3, yaw_deg: 180.0}
  colours:                    # RGB
    sky: [135, 170, 215]
    ground: [92, 110, 78]
    road: [72, 72, 76]
    junction: [78, 76, 80]
    marking: [235, 235, 235]
    centre_marking: [230, 190, 40]
    light_pole: [90, 90, 90]
    light: [[230, 30, 30], [240, 200, 30], [40, 220, 70]]   # by state: red, yellow, green
    vehicle: [[200, 40, 40], [40, 90, 200], [220, 220, 220], [30, 30, 30], [60, 160, 80], [230, 170, 30]]
  marking_width_m: 0.15
  dash_length_m: 3.0
  dash_gap_m: 6.0
  night_weathers: [14, 15, 16, 17, 18, 19, 20]   # LMDrive's night presets: darker palette
  night_brightness: 0.45
lidar:
  x: 1.3
  y: 0.0
  z: 2.5
  range_m: 85.0
  channels: 16
  upper_fov_deg: 10.0
  lower_fov_deg: -30.0
  azimuth_resolution_deg: 1.0 # per half sweep: 180 / resolution azimuths x channels rays
  noise_std_m: 0.01
  barrier_height_m: 1.0       # road edges are modelled as low walls (kerbs, rails, buildings)
  vehicle_intensity: 0.8
  barrier_intensity: 0.5
  ground_intensity: 0.2
gnss:
  noise_std_m: 0.0            # added to Observation.gps only (closed loop); measurements stay exact
