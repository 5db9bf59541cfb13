# Paper-sized LAD-Drive: LMDrive vision encoder, BERT-base Q-Former, LLaVA-v1.5-7B, d = 512.
# Inherits every key of tiny.yaml and overrides the sizes (documented in docs/model.md).
defaults:
  - tiny
  - override vision_encoder: lmdrive
  - _self_

name: lad_drive_paper
init_from: ${paths.lmdrive_ckpt}   # paper §IV-B: the AD-MLLM starts from LMDrive's checkpoint (LAD_LMDRIVE_CKPT)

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
