# `lad-data synth`: how expert drives become LMDrive-layout route folders.
min_route_frames: 32          # LMDrive drops routes shorter than this from dataset_index.txt
drop_failed_routes: true      # routes the expert did not complete (blocked, timed out) are not kept
drop_collision_routes: true   # routes where the expert collided are not kept (clean demonstrations)
timestamp_origin: "2026-01-01T00:00:00"   # route folder names carry a synthetic, seed-derived MM_DD_HH_MM_SS
timestamp_step_s: 61          # seconds between consecutive routes' timestamps
seed_stride_s: 100000         # seconds between the timestamps of different seeds
preview_routes: 4             # first routes shown in OUT/synth_preview.jpg: map + one camera frame (0 = none)
multiprocessing_context: spawn  # worker start method; spawn is safe inside processes that already run torch/OpenCV
