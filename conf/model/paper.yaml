# Paper-sized LAD-Drive: LMDrive vision encoder, BERT-base Q-Former, LLaVA-v1.5-7B, d = 512.
# Inherits every key of tiny.yaml and overrides the sizes (documented in docs/model.md).
defaults:
  - tiny
  - _self_

name: lad_drive_paper
init_from: ${paths.lmdrive_ckpt}   # paper §IV-B: the AD-MLLM starts from LMDrive's checkpoint (LAD_LMDRIVE_CKPT)

vision_encoder:
  kind: lmdrive
  checkpoint: ${oc.env:LAD_VISION_ENCODER_CKPT,null}
  require_checkpoint: true
  chunk_size: 20             # upstream encodes a 40-frame clip in 2 chunks
  embed_dim: 256
  rgb_backbone: resnet50d
  rgb_feature_index: 4       # stride-32 features (2048 channels)
  bev_crop: [5, 55]          # 60x60 BEV -> 50x50 cells, 1 m each
  bev_pool: 10               # 50x50 -> 10x10 = 100 BEV tokens
  num_queries: 6             # 1 traffic-light/stop + 5 waypoint queries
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
    stages: [[32, 4], [64, 6], [64, 6]]   # (width, convs) per stride-2 stage
    upsample_width: 64
    pillars:
      range_lo: [-25.0, -30.0]            # memfuser frame (forward, right), metres
      range_hi: [35.0, 30.0]
      pixels_per_meter: 4.0
      point_features: [32, 32]

qformer:
  hidden_size: 768
  num_layers: 12
  num_heads: 12
  intermediate_size: 3072
  cross_attention_frequency: 2
  max_position_embeddings: 512
  dropout: 0.1

llm:
  source: pretrained
  dtype: float16
  architecture:              # LLaVA-v1.5-7B; a real folder's config.json takes precedence
    hidden_size: 4096
    intermediate_size: 11008
    num_hidden_layers: 32
    num_attention_heads: 32
    num_key_value_heads: 32
    rms_norm_eps: 1.0e-5
    max_position_embeddings: 4096

tokenizer:
  kind: llama
  max_length: 64
  vocab_size: 32001          # LLaMA 32000 + [PAD]
  pad_id: 32000

diffusion:
  d_model: 512
  num_heads: 8
  ffn_dim: 2048
  anchor_encoder:
    point_embed_dim: 64
