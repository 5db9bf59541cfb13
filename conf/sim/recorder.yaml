# `lad-data synth`: how expert drives become LMDrive-layout route folders.
min_route_frames: 32          # LMDrive drops routes shorter than this from dataset_index.txt
drop_failed_routes: true      # routes the expert did not complete (blocked, timed out) are not kept
drop_collision_routes: true   # routes where the expert collided are not kept (clean demonstrations)
timestamp_origin: "2026-01-01T00:00:00"   # route folder names carry a synthetic, seed-derived MM_DD_HH_MM_SS
timestamp_step_s: 61          # seconds between consecutive routes' timestamps
seed_stride_s: 100000         # seconds between the timestamps of different seeds
preview_routes: 4             # first routes shown in OUT/synth_preview.jpg: map + one camera frame (0 = none)
multiprocessing_context: spawn  # worker start method; spawn is safe inside processes that already run torch/OpenCV
# Recovery demonstrations (lad_drive/sim/perturbation.py): seeded steering pulses added to the expert while it
# records. Frames whose future a pulse shapes carry no waypoint / lateral-label supervision (flag `perturbed` in
# measurements); the frames after it show the expert steering back. Off here; the embedded training data turns it on
# (conf/data/embedded.yaml, data.generate.synth_set).
perturbation:
  enabled: false
  mode: add                   # add: pulse + expert steer (the expert counters it at once) | replace: the pulse alone
  start_after_s: 3.0          # first pulse no earlier than this (s into the route), plus one interval
  interval_s: [6.0, 12.0]     # time from one pulse's end to the next one's start (uniform, s)
  duration_s: [0.6, 1.2]      # pulse length (uniform, s); triangular profile
  steer: [0.1, 0.3]           # peak added steer (CARLA units, uniform), random sign
  max_route_s: 3600.0         # pulses are scheduled up to this time
