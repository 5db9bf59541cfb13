"""The language model: a transformers Llama (LLaVA-v1.5-7B / Vicuna / LLaMA folder, or a small random one).

It receives ``[instruction tokens][T × Q visual tokens][pads]`` per clip and returns, for every frame j, the
last-layer hidden state at the frame's last query token (position ``len(instruction) + Q·(j+1) − 1``). The model
is causal, so frame j only sees the instruction and frames ≤ j, and one pass supervises every frame.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torch import nn
from transformers import LlamaConfig, LlamaModel
from transformers.models.llama.modeling_llama import LlamaRotaryEmbedding

from lad_drive.errors import ConfigError

ARCHITECTURE_KEYS = ("hidden_size", "intermediate_size", "num_hidden_layers", "num_attention_heads",
                     "num_key_value_heads", "rms_norm_eps", "max_position_embeddings", "rope_theta")
# Also taken from a folder's config.json when present: they change what the weights compute. A transformers 5
# folder keeps rope_theta inside rope_parameters (SmolLM2: 100000, not LlamaConfig's default 10000).
FOLDER_ONLY_KEYS = ("head_dim", "rope_parameters", "rope_scaling")


def llama_config(cfg, vocab_size: int, pad_token_id: int) -> LlamaConfig:
    """LlamaConfig from the folder's ``config.json`` (pretrained) or from ``model.llm.architecture`` (random)."""
    arch = {k: cfg.architecture[k] for k in ARCHITECTURE_KEYS if cfg.architecture.get(k) is not None}
    if cfg.source == "pretrained":
        folder = llm_folder(cfg)
        if folder is not None:
            with open(folder / "config.json", encoding="utf-8") as fh:
                folder_cfg = json.load(fh)
            arch = {k: folder_cfg[k] for k in ARCHITECTURE_KEYS + FOLDER_ONLY_KEYS if folder_cfg.get(k) is not None}
    return LlamaConfig(vocab_size=vocab_size, pad_token_id=pad_token_id, attn_implementation=cfg.attn_implementation,
                       **arch)


def llm_folder(cfg) -> Path | None:
    """The pretrained LLM folder; ``None`` only while building a skeleton on the meta device (no folder set, or
    not fetched yet: ``model.llm.architecture`` then gives the sizes, so `lad-eval params` needs no weights)."""
    on_meta = torch.empty(0).device.type == "meta"
    if cfg.path:
        folder = Path(str(cfg.path)).expanduser()
        if not (folder / "config.json").is_file():
            if on_meta:
                return None
            hint = f" (`lad-data {cfg.fetch}` writes it)" if cfg.get("fetch") else ""
            raise ConfigError(f"no LLM weights at {str(folder)!r} (config.json missing){hint}: "
                              "set model.llm.path or LAD_LLM_PATH")
        return folder
    if on_meta:
        return None
    raise ConfigError("model.llm.source is 'pretrained' but no folder is set: set model.llm.path or LAD_LLM_PATH")


class LanguageModel(nn.Module):
    def __init__(self, cfg, vocab_size: int, pad_token_id: int):
        super().__init__()
        if cfg.source not in ("random", "pretrained"):
            raise ConfigError(f"model.llm.source must be 'random' or 'pretrained', got {cfg.source!r}")
        self.config = llama_config(cfg, vocab_size, pad_token_id)
        self.hidden_size = self.config.hidden_size
        self.load_report = None
        folder = llm_folder(cfg) if cfg.source == "pretrained" else None
        if folder is None:
            self.model = LlamaModel(self.config)
        else:
            # Build weightless, then adopt the file's tensors: a 7B model is never initialised randomly in RAM.
            from lad_drive.models.checkpoints import load_llama_folder

            with torch.device("meta"):
                self.model = LlamaModel(self.config)
            self.load_report = load_llama_folder(self.model, folder)
            with torch.device("cpu"):  # the rotary table is a non-persistent buffer: recompute it for real
                self.model.rotary_emb = LlamaRotaryEmbedding(self.config)
        dtype = getattr(torch, str(cfg.dtype))
        self.model.to(dtype)

    def forward(self, instruction_ids: torch.Tensor, instruction_mask: torch.Tensor, visual: torch.Tensor,
                frame_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``visual`` [B, T, Q, H] → (readout [B, T, H], all query-token states [B, T, Q, H])."""
        batch, frames, queries, hidden = visual.shape
        text_len = instruction_ids.shape[1]
        lengths = instruction_mask.sum(dim=1)
        seq_len = text_len + frames * queries
        text = self.model.embed_tokens(instruction_ids) * instruction_mask[..., None].to(visual.dtype)
        seq = torch.cat([text.to(visual.dtype), visual.new_zeros(batch, seq_len - text_len, hidden)], dim=1)
        visual_pos = lengths[:, None] + torch.arange(frames * queries, device=visual.device)[None]
        seq = seq.scatter(1, visual_pos[..., None].expand(-1, -1, hidden), visual.reshape(batch, -1, hidden))
        attention = torch.zeros(batch, seq_len, dtype=torch.long, device=visual.device)
        attention[:, :text_len] = instruction_mask.long()
        attention = attention.scatter(1, visual_pos, frame_mask.repeat_interleave(queries, dim=1).long())
        dtype = next(self.model.parameters()).dtype
        states = self.model(inputs_embeds=seq.to(dtype), attention_mask=attention).last_hidden_state
        query_states = states.gather(1, visual_pos[..., None].expand(-1, -1, states.shape[-1]))
        query_states = query_states.view(batch, frames, queries, -1)
        return query_states[:, :, -1], query_states
