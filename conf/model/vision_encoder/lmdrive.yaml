# LMDrive's vision encoder (memfuser: ResNet-50d per camera, PointPillars lidar, a transformer with traffic and
# waypoint queries; lad_drive/models/vision/memfuser.py), loaded from LMDrive's released weights and frozen (paper).
defaults:
  - lmdrive_schema           # lad_drive/schemas/model.py LMDriveVisionEncoder: every key typed
  - _self_

kind: lmdrive
checkpoint: ${oc.env:LAD_VISION_ENCODER_CKPT,null}   # LMDrive encoder weights
require_checkpoint: true
frozen: true
chunk_size: 20               # upstream encodes a 40-frame clip in 2 chunks
embed_dim: 256
views: [front, left, right, rear, center]
rgb_backbone: resnet50d
rgb_feature_index: 4         # stride-32 features (2048 channels)
bev_crop: [5, 55]            # 60x60 BEV -> 50x50 cells, 1 m each
bev_pool: 10                 # 50x50 -> 10x10 = 100 BEV tokens
num_queries: 6               # 1 traffic-light/stop + 5 waypoint queries
position_temperature: 10000.0
num_heads: 8
ffn_dim: 2048
dropout: 0.1
encoder_layers: 1
decoder_layers: 3
waypoint_gru_hidden: 64
traffic_head_extra: 32
traffic_head_hidden: 64
lidar:
  bn_eps: 1.0e-3
  bn_momentum: 0.01
  stages: [[32, 4], [64, 6], [64, 6]]   # (width, convs) per stride-2 stage
  upsample_width: 64
  pillars:
    range_lo: [-25.0, -30.0]            # memfuser frame (forward, right), metres
    range_hi: [35.0, 30.0]
    pixels_per_meter: 4.0
    point_features: [32, 32]
