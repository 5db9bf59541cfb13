# The small CPU encoder (lad_drive/models/vision/small.py): strided convolutions per camera, a pillar grid for the
# lidar, one attention block. The embedded default's encoder, perception-pretrained then frozen (docs/model.md).
defaults:
  - small_schema             # lad_drive/schemas/model.py SmallVisionEncoder: every key typed
  - _self_

kind: small
checkpoint: null             # encoder weights (the pipeline points it at the pretrain_encoder stage's output)
require_checkpoint: false
frozen: true
chunk_size: 64               # frames per encoder call (bounds memory)
embed_dim: 64
views: [front, left, right, rear, center]
camera_grids: {front: 2, left: 1, right: 1, rear: 1, center: 1}   # tokens per view = grid^2
camera_widths: [16, 32, 64]
camera_kernels_strides: [[5, 4], [3, 2], [3, 2]]
lidar_grid: 4
num_heads: 4
ffn_dim: 128
dropout: 0.0
init_std: 0.02
lidar:
  bn_eps: 1.0e-3
  bn_momentum: 0.01
  pillars:
    range_lo: [-16.0, -32.0]   # ego frame (x forward, y left), metres
    range_hi: [48.0, 32.0]
    pixels_per_meter: 0.5
    point_features: [16]
