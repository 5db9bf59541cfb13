# LAD-Drive on a real pretrained LLM: SmolLM2-135M-Instruct (LLaMA architecture, 134.5 M parameters, hidden 576,
# 30 layers), frozen, with its own tokenizer — the paper path (llm.source: pretrained) at a size a CPU can train.
# Inherits every key of tiny.yaml (documented in docs/model.md); the small encoder, Q-Former and decoder widths stay,
# the heads take the LLM's width: action decoder 576 -> 576 -> 6, bottleneck 576 -> d. The folder is written once by
# `lad-data smol-llm` (make smol-llm), which the llm_weights stage of experiment=smol runs on first use.
defaults:
  - tiny
  - _self_

name: lad_drive_smol

llm:
  source: pretrained
  path: ${paths.data_dir}/smol/SmolLM2-135M-Instruct
  fetch: smol-llm
  frozen: true               # the paper's setting; gradients still flow through it to the Q-Former
  dtype: float32             # bf16 autocast was slower than float32 on a 2-core Xeon without AMX (issue 13)
  architecture:              # SmolLM2-135M; the folder's config.json takes precedence (these size meta builds without it)
    hidden_size: 576
    intermediate_size: 1536
    num_hidden_layers: 30
    num_attention_heads: 9
    num_key_value_heads: 3
    rms_norm_eps: 1.0e-5
    max_position_embeddings: 8192
    rope_theta: 100000.0

tokenizer:
  kind: llama                # the LLM folder's tokenizer (here a byte-level BPE, not sentencepiece)
  max_length: 64             # LMDrive's max_txt_len
  vocab_size: 49152          # only read by meta-device skeletons; SmolLM2 has a pad token (<|im_end|>), so no [PAD] row
  pad_id: 2
