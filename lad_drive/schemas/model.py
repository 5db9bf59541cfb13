"""The typed shape of a model config (``conf/model/``: tiny, smol, paper): every section and key with its type.

``conf/model/tiny.yaml`` extends :class:`ModelConfig` (stored as ``model/schema``, lad_drive/schemas/__init__.py),
so ``model.diffusion.d_model=big`` or a misspelt key in a user's model file fails when the config is composed.
The vision encoder is a subgroup with one dataclass per kind (``conf/model/vision_encoder/small.yaml`` extends
:class:`SmallVisionEncoder`, ``lmdrive.yaml`` :class:`LMDriveVisionEncoder`): a config holds its encoder's keys
only. A checkpoint's own model config is *not* merged onto it: checkpoints carry the config they were trained
with, and the code reads keys added since with their defaults.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from omegaconf import MISSING


@dataclass
class Pillars:
    range_lo: list[float] = MISSING
    range_hi: list[float] = MISSING
    pixels_per_meter: float = MISSING
    point_features: list[int] = MISSING


@dataclass
class LidarBranch:
    pillars: Pillars = field(default_factory=Pillars)
    bn_eps: float = MISSING
    bn_momentum: float = MISSING


@dataclass
class LMDriveLidarBranch(LidarBranch):
    stages: list[Any] = MISSING  # [[width, blocks], ...]
    upsample_width: int = MISSING


@dataclass
class VisionEncoder:
    """The keys both encoders read; each kind is a file of ``conf/model/vision_encoder/`` typed by its own
    subclass, so a composed config carries exactly its encoder's keys."""

    kind: str = MISSING  # small | lmdrive
    checkpoint: str | None = MISSING
    require_checkpoint: bool = MISSING
    frozen: bool = MISSING
    chunk_size: int = MISSING
    embed_dim: int = MISSING
    views: list[str] = MISSING
    num_heads: int = MISSING
    ffn_dim: int = MISSING
    dropout: float = MISSING


@dataclass
class SmallVisionEncoder(VisionEncoder):
    """``vision_encoder: small`` (lad_drive/models/vision/small.py)."""

    lidar: LidarBranch = field(default_factory=LidarBranch)
    camera_grids: dict[str, int] = field(default_factory=dict)
    camera_widths: list[int] = MISSING
    camera_kernels_strides: list[Any] = MISSING  # [[kernel, stride], ...]
    lidar_grid: int = MISSING
    init_std: float = MISSING


@dataclass
class LMDriveVisionEncoder(VisionEncoder):
    """``vision_encoder: lmdrive`` (lad_drive/models/vision/memfuser.py)."""

    lidar: LMDriveLidarBranch = field(default_factory=LMDriveLidarBranch)
    rgb_backbone: str = MISSING
    rgb_feature_index: int = MISSING
    bev_crop: list[int] = MISSING
    bev_pool: int = MISSING
    num_queries: int = MISSING
    position_temperature: float = MISSING
    encoder_layers: int = MISSING
    decoder_layers: int = MISSING
    waypoint_gru_hidden: int = MISSING
    traffic_head_extra: int = MISSING
    traffic_head_hidden: int = MISSING


@dataclass
class QFormer:
    hidden_size: int = MISSING
    num_layers: int = MISSING
    num_heads: int = MISSING
    intermediate_size: int = MISSING
    cross_attention_frequency: int = MISSING
    max_position_embeddings: int = MISSING
    num_queries: int = MISSING
    dropout: float = MISSING
    init_std: float = MISSING
    attn_implementation: str = MISSING  # transformers' sdpa | eager


@dataclass
class LLMArchitecture:
    hidden_size: int = MISSING
    intermediate_size: int = MISSING
    num_hidden_layers: int = MISSING
    num_attention_heads: int = MISSING
    num_key_value_heads: int = MISSING
    rms_norm_eps: float = MISSING
    max_position_embeddings: int = MISSING
    rope_theta: float | None = None  # None: the LLaMA default


@dataclass
class LLM:
    source: str = MISSING  # random | pretrained
    path: str | None = MISSING
    fetch: str | None = MISSING
    frozen: bool = MISSING
    dtype: str = MISSING
    attn_implementation: str = MISSING
    architecture: LLMArchitecture = field(default_factory=LLMArchitecture)


@dataclass
class Tokenizer:
    kind: str = MISSING  # word | llama
    max_length: int = MISSING
    vocab_size: int | None = MISSING
    pad_id: int = MISSING


@dataclass
class ActionDecoder:
    hidden_dim: int | None = MISSING
    longitudinal: bool = MISSING
    supervised: Any = MISSING  # auto | true | false


@dataclass
class Regression:
    hidden_dim: int | None = MISSING


@dataclass
class HeadingHead:
    enabled: bool = MISSING
    hidden_dim: int = MISSING
    scale_deg: float = MISSING
    max_correction_deg: float = MISSING
    loss_weight: float = MISSING
    standardise_eps: float = MISSING


@dataclass
class DrivableHead:
    enabled: bool = MISSING
    hidden_dim: int = MISSING
    loss_weight: float = MISSING
    filter_modes: bool = MISSING
    threshold: float = MISSING
    standardise_eps: float = MISSING


@dataclass
class StateIntent:
    use_ego: bool = MISSING
    use_lateral: bool = MISSING
    use_longitudinal: bool = MISSING
    use_target_point: bool = MISSING
    target_point_scale_m: float = MISSING
    target_point_dropout: float = MISSING


@dataclass
class AnchorEncoder:
    point_embed_dim: int = MISSING
    sine_scale: float = MISSING
    sine_temperature: float = MISSING


@dataclass
class Box:
    low: list[float] = MISSING
    high: list[float] = MISSING


@dataclass
class PlaceholderAnchors:
    max_speed: float = MISSING
    max_curvature: float = MISSING
    box_margin: float = MISSING


@dataclass
class Schedule:
    num_train_timesteps: int = MISSING
    beta_schedule: str = MISSING
    beta_start: float = MISSING
    beta_end: float = MISSING
    clip_sample: bool = MISSING
    clip_sample_range: float = MISSING
    set_alpha_to_one: bool = MISSING
    t_trunc: int = MISSING
    parity_scheduler_steps: int = MISSING


@dataclass
class Diffusion:
    d_model: int = MISSING
    bottleneck: str = MISSING  # mlp | bypass
    num_layers: int = MISSING
    num_heads: int = MISSING
    ffn_dim: int = MISSING
    dropout: float = MISSING
    time_hidden: int | None = MISSING
    time_max_period: float = MISSING
    confidence_prior: float = MISSING
    ego_dim: int = MISSING
    num_modes: int = MISSING
    intent_film: bool = MISSING
    upstream_parity: bool = MISSING
    deterministic: bool = MISSING
    inference_seed: int = MISSING
    state_intent: StateIntent = field(default_factory=StateIntent)
    anchor_encoder: AnchorEncoder = field(default_factory=AnchorEncoder)
    parity_box: Box = field(default_factory=Box)
    placeholder_anchors: PlaceholderAnchors = field(default_factory=PlaceholderAnchors)
    schedule: Schedule = field(default_factory=Schedule)


@dataclass
class Loss:
    lambda_wp: float = MISSING
    lambda_cls: float = MISSING
    focal: bool = MISSING
    focal_gamma: float = MISSING
    focal_alpha: float = MISSING
    regression_lambda_wp: float = MISSING
    regression_lambda_end: float = MISSING
    cls_reduction: str = MISSING
    belief_teacher_forcing: float = MISSING


@dataclass
class ModelConfig:
    name: str = MISSING
    kind: str = MISSING  # diffusion (LAD-Drive) | regression (LMDrive's heads)
    init_from: str | None = MISSING
    vision_encoder: Any = MISSING  # a VisionEncoder subclass, chosen by the model file's vision_encoder default
    qformer: QFormer = field(default_factory=QFormer)
    llm: LLM = field(default_factory=LLM)
    tokenizer: Tokenizer = field(default_factory=Tokenizer)
    action_decoder: ActionDecoder = field(default_factory=ActionDecoder)
    regression: Regression = field(default_factory=Regression)
    heading_head: HeadingHead = field(default_factory=HeadingHead)
    drivable_head: DrivableHead = field(default_factory=DrivableHead)
    diffusion: Diffusion = field(default_factory=Diffusion)
    loss: Loss = field(default_factory=Loss)
