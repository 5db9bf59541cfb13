"""The action-aware diffusion decoder (paper §III-B): refines noisy trajectory anchors given the LLM state and the
state-intent vector c = ego ⊕ p̂.

Per refinement layer: MHCA(z_a, h′, h′) → MHCA(·, z_si, z_si) → FFN → timestep scale/shift (FiLM) [→ z_si scale/shift
with ``intent_film``] → offset head (added to the layer's input trajectory) and confidence head. ``num_layers``
such layers, each with its own weights, form the cascade (the second refines the first's detached output); the
same decoder is reused at every denoising step. ``upstream_parity`` reproduces the released FFN without residual;
the default is LN(f + FFN(f)).

Written as the paper describes it, in one dtype; the deployment path (conditioning computed once per frame, the
single-key attention shortcut, per-mode dtypes, packed weights) is ``lad_drive/models/inference.py``, which transforms
a trained decoder and is tested to compute the same.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from lad_drive.constants import NUM_WAYPOINTS


def sine_embedding(values: torch.Tensor, dim: int, scale: float, temperature: float) -> torch.Tensor:
    """Fixed sine/cosine embedding of scalars [...] → [..., dim] (interleaved sin/cos, DETR-style frequencies)."""
    freq = temperature ** (2 * (torch.arange(dim, device=values.device) // 2) / dim)
    angles = values[..., None].float() * scale / freq
    return torch.stack([angles[..., 0::2].sin(), angles[..., 1::2].cos()], dim=-1).flatten(-2)


class SinusoidalTimestep(nn.Module):
    """Timestep t → [sin(t·w_i), cos(t·w_i)] (transformer-style), no parameters."""

    def __init__(self, dim: int, max_period: float):
        super().__init__()
        self.dim, self.max_period = dim, max_period

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freq = torch.exp(-math.log(self.max_period) * torch.arange(half, device=t.device) / (half - 1))
        angles = t.float()[:, None] * freq[None]
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


class AnchorEncoder(nn.Module):
    """Trajectory [N, K, T, 2] (metres) → z_a [N, K, d]: per-point sine embedding, then a 2-layer MLP."""

    def __init__(self, cfg, d: int):
        super().__init__()
        self.point_dim = int(cfg.point_embed_dim)
        self.scale, self.temperature = float(cfg.sine_scale), float(cfg.sine_temperature)
        self.mlp = nn.Sequential(nn.Linear(NUM_WAYPOINTS * 2 * self.point_dim, d), nn.ReLU(), nn.LayerNorm(d),
                                 nn.Linear(d, d))

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        # Second coordinate first, then the first (the released checkpoint's layout).
        emb = torch.cat([sine_embedding(points[..., 1], self.point_dim, self.scale, self.temperature),
                         sine_embedding(points[..., 0], self.point_dim, self.scale, self.temperature)], dim=-1)
        return self.mlp(emb.flatten(-2))


class FeatureBottleneck(nn.Module):
    """h_LLM (4096) → h′ (d) by a 2-layer MLP; ``bypass`` feeds the raw state (Table 4, d = LLM width)."""

    def __init__(self, mode: str, in_dim: int, d: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_dim, d), nn.ReLU(), nn.Linear(d, d)) if mode == "mlp" else nn.Identity()

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return self.net(h)


class StateIntentEncoder(nn.Module):
    """c = ego status ⊕ meta-action probabilities → z_si (2-layer MLP)."""

    def __init__(self, in_dim: int, d: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_dim, d), nn.ReLU(), nn.Linear(d, d))

    def forward(self, c: torch.Tensor) -> torch.Tensor:
        return self.net(c)


class TimeEmbedding(nn.Module):
    def __init__(self, d: int, hidden: int, max_period: float):
        super().__init__()
        self.net = nn.Sequential(SinusoidalTimestep(d, max_period), nn.Linear(d, hidden), nn.Mish(), nn.Linear(hidden, d))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        return self.net(t)


class TimestepFiLM(nn.Module):
    """f·(1 + scale) + shift, with [scale, shift] = Linear(Mish(row)); ``row`` (the timestep embedding, or z_si for
    the intent FiLM) has one row per frame, or a single row shared by all frames."""

    def __init__(self, d: int):
        super().__init__()
        self.net = nn.Sequential(nn.Mish(), nn.Linear(d, 2 * d))

    def forward(self, f: torch.Tensor, t_emb: torch.Tensor) -> torch.Tensor:
        scale, shift = self.net(t_emb)[:, None].chunk(2, dim=-1)
        return f * (1 + scale) + shift


class ConfidenceHead(nn.Module):
    def __init__(self, d: int, prior: float):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.LayerNorm(d), nn.Linear(d, d), nn.ReLU(),
                                 nn.LayerNorm(d), nn.Linear(d, 1))
        nn.init.constant_(self.net[-1].bias, -math.log((1 - prior) / prior))

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        return self.net(f)[..., 0]


class OffsetHead(nn.Module):
    def __init__(self, d: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, d), nn.ReLU(), nn.Linear(d, NUM_WAYPOINTS * 2))

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        return self.net(f).view(*f.shape[:-1], NUM_WAYPOINTS, 2)


class RefinementLayer(nn.Module):
    def __init__(self, cfg, d: int, use_state_intent: bool, upstream_parity: bool):
        super().__init__()
        heads, dropout = int(cfg.num_heads), float(cfg.dropout)
        self.ffn_residual = not upstream_parity
        self.context_attention = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.norm1 = nn.LayerNorm(d)
        self.dropout = nn.Dropout(dropout)
        if use_state_intent:
            self.state_intent_attention = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
            self.norm2 = nn.LayerNorm(d)
        else:
            self.state_intent_attention = None
        self.ffn = nn.Sequential(nn.Linear(d, int(cfg.ffn_dim)), nn.ReLU(), nn.Linear(int(cfg.ffn_dim), d))
        self.norm3 = nn.LayerNorm(d)
        self.time_film = TimestepFiLM(d)
        # ``intent_film``: z_si also scales and shifts every mode's features. Attention over z_si's single token
        # only *adds* one vector to all modes, which the decoder can learn to ignore; a product cannot be ignored.
        self.intent_film = TimestepFiLM(d) if use_state_intent and bool(cfg.get("intent_film", False)) else None
        self.confidence_head = ConfidenceHead(d, float(cfg.confidence_prior))
        self.offset_head = OffsetHead(d)

    def forward(self, z_a: torch.Tensor, context: torch.Tensor, z_si: torch.Tensor | None, t_emb: torch.Tensor,
                points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mode features z_a [N, K, d], context h′ [N, M, d], z_si [N, 1, d] (or None), timestep embedding [N or 1,
        d] and the layer's input trajectories [N, K, T, 2] → (refined trajectories, confidence logits [N, K])."""
        attended = self.context_attention(z_a, context, context, need_weights=False)[0]
        f = self.norm1(z_a + self.dropout(attended))
        if self.state_intent_attention is not None:
            attended = self.state_intent_attention(f, z_si, z_si, need_weights=False)[0]
            f = self.norm2(f + self.dropout(attended))
        f = self.modulate(f, t_emb, z_si)
        return points + self.offset_head(f), self.confidence_head(f)

    def modulate(self, f: torch.Tensor, t_emb: torch.Tensor, z_si: torch.Tensor | None) -> torch.Tensor:
        """What follows the two attentions: the FFN, then the timestep FiLM (and the intent FiLM)."""
        f = self.norm3(f + self.ffn(f) if self.ffn_residual else self.ffn(f))
        f = self.time_film(f, t_emb)
        if self.intent_film is not None:
            f = self.intent_film(f, z_si[:, 0])
        return f


class DiffusionDecoder(nn.Module):
    """Shared decoder evaluated once per denoising step; returns every cascade layer's (points, logits)."""

    def __init__(self, cfg, llm_hidden: int, state_intent_dim: int, upstream_parity: bool):
        super().__init__()
        d = llm_hidden if cfg.bottleneck == "bypass" else int(cfg.d_model)
        self.d_model = d
        self.anchor_encoder = AnchorEncoder(cfg.anchor_encoder, d)
        self.bottleneck = FeatureBottleneck(cfg.bottleneck, llm_hidden, d)
        self.state_intent = StateIntentEncoder(state_intent_dim, d) if state_intent_dim > 0 else None
        self.time_embedding = TimeEmbedding(d, int(cfg.time_hidden or d), float(cfg.time_max_period))
        self.layers = nn.ModuleList(
            [RefinementLayer(cfg, d, self.state_intent is not None, upstream_parity) for _ in range(int(cfg.num_layers))]
        )

    def condition(self, context: torch.Tensor, state_intent: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """The frame's part of a decoder call: h′ [N, M, d] (the bottleneck of ``context``) and z_si [N, 1, d] (None
        without a state-intent vector)."""
        h = self.bottleneck(context)
        return h, None if self.state_intent is None else self.state_intent(state_intent)[:, None]

    def forward(self, points: torch.Tensor, t: torch.Tensor, context: torch.Tensor,
                state_intent: torch.Tensor | None = None) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """``points`` [N, K, T, 2] noisy trajectories (metres), ``t`` [N] (or [1]: one timestep for every frame),
        ``context`` [N, M, H_llm], ``state_intent`` [N, c] → per layer (refined points [N, K, T, 2], logits [N, K])."""
        h, z_si = self.condition(context, state_intent)
        t_emb = self.time_embedding(t)
        z_a = self.anchor_encoder(points)
        outputs = []
        for layer in self.layers:
            refined, logits = layer(z_a, h, z_si, t_emb, points)
            outputs.append((refined, logits))
            points = refined.detach()
        return outputs
