"""LADDriveModel: vision encoder → Q-Former → LLM → action decoder + diffusion decoder (or LMDrive regression heads).

Implements contract C3 (``docs/architecture.md``): ``encode_frames``, ``predict``, ``training_loss`` and
``tokenizer``. Frames are processed only where ``frame_mask`` is true; anchors and the normalisation box are
buffers saved with the weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from omegaconf import OmegaConf
from torch import nn

from lad_drive.constants import NUM_LATERAL_ACTIONS, NUM_LONGITUDINAL_ACTIONS
from lad_drive.data.frames import ego_to_lmdrive_ego, lmdrive_ego_to_ego
from lad_drive.errors import ConfigError
from lad_drive.models import losses
from lad_drive.models.checkpoints import load_vision_encoder_weights
from lad_drive.models.diffusion_decoder import DiffusionDecoder
from lad_drive.models.drivable_head import DrivableHead
from lad_drive.models.frozen_weights import fully_frozen
from lad_drive.models.heading_head import HeadingHead, turn_points
from lad_drive.models.heads import ActionDecoder, RegressionHeads
from lad_drive.models.llm import LanguageModel
from lad_drive.models.qformer import InstructionQFormer
from lad_drive.models.truncated_diffusion import TrajectoryNormaliser, TruncatedDDIM
from lad_drive.models.vision import build_vision_encoder, encode_valid_frames

KINDS = ("diffusion", "regression")


@dataclass(frozen=True)
class HeadInputs:
    """The heads' inputs at inference (:meth:`LADDriveModel.inference_rows`): readout [N, H], decoder context
    [N, 1, H], ego rows [N, E] in the heading head's frame, vision tokens [N, K, C] (None without them) and the
    heading head's δ̂ [N] (None without the head)."""

    readout: torch.Tensor
    context: torch.Tensor
    ego: torch.Tensor
    tokens: torch.Tensor | None
    delta: torch.Tensor | None


def _frame_matrix(convert) -> torch.Tensor:
    """Matrix M of a linear frame conversion (row vectors: p_out = p_in @ M), taken from lad_drive.data.frames."""
    return torch.from_numpy(np.asarray(convert(np.eye(2)), dtype=np.float32))


def _in_frame(points: torch.Tensor, matrix: torch.Tensor) -> torch.Tensor:
    """``points @ matrix`` for [..., 2] points and a 2×2 frame matrix, always in float32: as elementwise ops it is
    exempt from autocast, which would round metres to bf16 (≈ 0.1 m at 30 m) in training targets and samples."""
    points, matrix = points.float(), matrix.float()
    return points[..., :1] * matrix[0] + points[..., 1:2] * matrix[1]


class LADDriveModel(nn.Module):
    def __init__(self, cfg, anchors: torch.Tensor, box: tuple[list[float], list[float]], tokenizer):
        super().__init__()
        if cfg.kind not in KINDS:
            raise ConfigError(f"model.kind must be one of {KINDS}, got {cfg.kind!r}")
        self.cfg = cfg
        self.kind = cfg.kind
        self.tokenizer = tokenizer
        vocab_size = tokenizer.vocab_size if tokenizer is not None else int(cfg.tokenizer.vocab_size)
        pad_id = tokenizer.pad_id if tokenizer is not None else int(cfg.tokenizer.pad_id)
        self.vision_encoder = build_vision_encoder(cfg.vision_encoder)
        self.encoder_load_report = self._load_encoder_weights(cfg.vision_encoder)
        self.llm = LanguageModel(cfg.llm, vocab_size, pad_id)
        hidden = self.llm.hidden_size
        self.qformer = InstructionQFormer(cfg.qformer, int(cfg.vision_encoder.embed_dim), hidden, vocab_size, pad_id)
        self.action_decoder = ActionDecoder(cfg.action_decoder, hidden)
        self.chunk_size = int(cfg.vision_encoder.chunk_size)
        self.heading_head = None
        hcfg = cfg.get("heading_head")
        if hcfg is not None and bool(hcfg.enabled):
            self.heading_head = HeadingHead(hcfg, int(getattr(self.vision_encoder, "num_tokens", 0)),
                                            int(cfg.vision_encoder.embed_dim))
        if self.kind == "diffusion":
            self._build_diffusion(cfg.diffusion, anchors, box, hidden)
        else:
            self.regression_heads = RegressionHeads(cfg.regression, hidden)
        self.drivable_head = None
        dcfg = cfg.get("drivable_head")
        if dcfg is not None and bool(dcfg.enabled):
            # Built last, on a forked RNG: every other weight, and every later random draw of the run (diffusion
            # noise, timesteps), is what it would be without the head — its effect is its own, measurably.
            with torch.random.fork_rng(devices=[]):
                self.drivable_head = DrivableHead(dcfg, int(getattr(self.vision_encoder, "num_tokens", 0)),
                                                  int(cfg.vision_encoder.embed_dim))
        self.vision_encoder.requires_grad_(not cfg.vision_encoder.frozen)
        self.llm.requires_grad_(not cfg.llm.frozen)
        self.train()

    def _build_diffusion(self, dcfg, anchors: torch.Tensor, box, hidden: int) -> None:
        si = dcfg.state_intent
        if si.use_longitudinal and not self.cfg.action_decoder.longitudinal:
            raise ConfigError("model.diffusion.state_intent.use_longitudinal needs model.action_decoder.longitudinal")
        if dcfg.bottleneck not in ("mlp", "bypass"):
            raise ConfigError(f"model.diffusion.bottleneck must be 'mlp' or 'bypass', got {dcfg.bottleneck!r}")
        if not 0.0 <= float(si.target_point_dropout) < 1.0:
            raise ConfigError(f"model.diffusion.state_intent.target_point_dropout must be in [0, 1), "
                              f"got {si.target_point_dropout}")
        if si.use_target_point and float(si.target_point_scale_m) <= 0:
            raise ConfigError(f"model.diffusion.state_intent.target_point_scale_m must be > 0, "
                              f"got {si.target_point_scale_m}")
        state_dim = (int(dcfg.ego_dim) if si.use_ego else 0) + (NUM_LATERAL_ACTIONS if si.use_lateral else 0)
        state_dim += NUM_LONGITUDINAL_ACTIONS if si.use_longitudinal else 0
        state_dim += 2 if si.use_target_point else 0
        self.upstream_parity = bool(dcfg.upstream_parity)
        self.diffusion_decoder = DiffusionDecoder(dcfg, hidden, state_dim, self.upstream_parity)
        self.schedule = TruncatedDDIM(dcfg.schedule, self.upstream_parity)
        self.register_buffer("anchors", anchors.float().clone())
        # The decoder works in the released code's LMDrive frame under upstream_parity, in the ego frame otherwise.
        to_dec = _frame_matrix(ego_to_lmdrive_ego) if self.upstream_parity else torch.eye(2, device="cpu")
        from_dec = _frame_matrix(lmdrive_ego_to_ego) if self.upstream_parity else torch.eye(2, device="cpu")
        self.register_buffer("to_decoder_frame", to_dec, persistent=False)
        self.register_buffer("from_decoder_frame", from_dec, persistent=False)
        if self.upstream_parity:
            box = (list(dcfg.parity_box.low), list(dcfg.parity_box.high))
        self.normaliser = TrajectoryNormaliser(*box)
        if not self.upstream_parity:
            normed = self.normaliser.normalise(anchors.float())
            if normed.abs().max() > 1:
                raise ConfigError("an anchor lies outside anchor_stats.json normalisation box: rerun `lad-data anchors`")
        self.deterministic = bool(dcfg.deterministic)
        self.inference_seed = int(dcfg.inference_seed)

    def _load_encoder_weights(self, vcfg):
        """``model.vision_encoder.checkpoint`` (None when unset and not required)."""
        if not vcfg.checkpoint:
            if vcfg.require_checkpoint and torch.empty(0).device.type != "meta":
                raise ConfigError("the vision encoder needs weights: set model.vision_encoder.checkpoint "
                                  "or LAD_VISION_ENCODER_CKPT")
            return None
        return load_vision_encoder_weights(self.vision_encoder, vcfg)

    # --- C3 ----------------------------------------------------------------------------------------------

    def train(self, mode: bool = True):
        """Fully frozen parts (the encoder, the LLM, whatever ``training.freeze`` froze) stay in eval mode
        (BatchNorm statistics and dropout untouched) while the rest trains.

        "Frozen" is read from ``requires_grad`` each time, so a training recipe that unfreezes a part later
        (``training.unfreeze``) gets it back in train mode."""
        super().train(mode)
        for part in self.children():
            if fully_frozen(part):
                part.eval()
        return self

    def encode_frames(self, features: dict[str, torch.Tensor]) -> torch.Tensor:
        """Vision tokens [B, T, N, C]; precomputed ``vision_tokens`` pass through; chunked over valid frames."""
        if "vision_tokens" in features:
            return features["vision_tokens"]
        with torch.set_grad_enabled(torch.is_grad_enabled() and not _is_frozen(self.vision_encoder)):
            return encode_valid_frames(self.vision_encoder, features, self.chunk_size)

    def forward(self, features: dict[str, torch.Tensor], generator: torch.Generator | None = None) -> dict:
        return self.predict(features, generator)

    def frame_queries(self, features: dict[str, torch.Tensor]) -> torch.Tensor:
        """The Q-Former's LLM tokens [B, T, Q, H] of every frame (zeros where ``frame_mask`` is false);
        precomputed ``frame_queries`` pass through.

        Frame j's tokens depend only on its own vision tokens and the clip's instruction: the Q-Former's queries
        cross-attend to that one frame and self-attend to the instruction, never to other frames. So the
        closed-loop agent computes them once per buffered frame (its buffer resets on an instruction change).
        """
        frame_mask = features["frame_mask"]
        if "frame_queries" in features:
            queries = features["frame_queries"]
            if tuple(queries.shape[:2]) != tuple(frame_mask.shape):
                raise ValueError(f"frame_queries {list(queries.shape)} do not match frame_mask {list(frame_mask.shape)}")
            return queries
        batch, frames = frame_mask.shape
        tokens = self.encode_frames(features)
        valid = frame_mask.reshape(-1)
        clip_of_frame = torch.arange(batch, device=frame_mask.device).repeat_interleave(frames)[valid]
        ids, mask = features["instruction_ids"], features["instruction_mask"]
        queries = self.qformer(tokens.flatten(0, 1)[valid].float(), ids[clip_of_frame], mask[clip_of_frame])
        visual = queries.new_zeros((batch * frames, *queries.shape[1:]))
        visual[valid] = queries
        return visual.view(batch, frames, *queries.shape[1:])

    def _backbone(self, features: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """(readout [B, T, H], query-token states [B, T, Q, H]) of the LLM."""
        visual = self.frame_queries(features)
        return self.llm(features["instruction_ids"], features["instruction_mask"], visual, features["frame_mask"])

    def _state_intent(self, ego: torch.Tensor, actions: dict[str, torch.Tensor],
                      lateral_probs: torch.Tensor | None = None) -> torch.Tensor | None:
        """c = ego ⊕ p̂ (⊕ longitudinal p̂) (⊕ target point); ``ego`` is a row of :meth:`rows` (the ego status, then
        the target point when the model reads one); ``lateral_probs`` is the p̂ to condition on when the caller
        already has it (inference: the prediction's own or a forced one), else the softmax of the action decoder's
        logits."""
        si = self.cfg.diffusion.state_intent
        ego_dim = int(self.cfg.diffusion.ego_dim)
        parts = [ego[:, :ego_dim]] if si.use_ego else []
        if si.use_lateral:
            parts.append(actions["lateral_logits"].float().softmax(-1) if lateral_probs is None else lateral_probs)
        if si.use_longitudinal:
            parts.append(actions["longitudinal_logits"].float().softmax(-1))
        if si.use_target_point:
            parts.append(ego[:, ego_dim:])
        return torch.cat(parts, dim=-1) if parts else None

    def _target_point_seen_from(self, ego: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
        """``ego`` rows with the target point turned into the frame the trajectory heads predict in: that of a car
        turned by −δ (the heading head's frame, see training_loss), so the point and the path share one frame."""
        if not self.cfg.diffusion.state_intent.use_target_point:
            return ego
        d = int(self.cfg.diffusion.ego_dim)
        return torch.cat([ego[:, :d], turn_points(ego[:, d:], -delta)], dim=-1)

    def _drop_target_point(self, ego: torch.Tensor) -> torch.Tensor:
        """Training only: zero the target point of a random share of rows, so p̂ keeps a say in the decoder."""
        si = self.cfg.diffusion.state_intent
        p = float(si.target_point_dropout)
        if not (si.use_target_point and self.training and p > 0):
            return ego
        d = int(self.cfg.diffusion.ego_dim)
        keep = (torch.rand(ego.shape[0], 1, device=ego.device) >= p).to(ego.dtype)
        return torch.cat([ego[:, :d], ego[:, d:] * keep], dim=-1)

    def _decode(self, points_ego: torch.Tensor, t: torch.Tensor, context: torch.Tensor, state: torch.Tensor | None):
        """Decoder call in ego-frame metres (frame change for upstream parity handled here); a deployment decoder
        (lad_drive/models/inference.py) may skip confidences nothing reads (``None`` logits)."""
        outs = self.diffusion_decoder(self._to_decoder_frame(points_ego), t, context, state)
        return [(self._from_decoder_frame(p), None if c is None else c.float()) for p, c in outs]

    def _to_decoder_frame(self, points_ego: torch.Tensor) -> torch.Tensor:
        """Ego frame → the decoder's frame, in float32 (the identity unless upstream_parity, so skipped: its
        elementwise form costs ~10 small ops per call)."""
        return _in_frame(points_ego, self.to_decoder_frame) if self.upstream_parity else points_ego.float()

    def _from_decoder_frame(self, points: torch.Tensor) -> torch.Tensor:
        return _in_frame(points, self.from_decoder_frame) if self.upstream_parity else points.float()

    def _normalise(self, points_ego: torch.Tensor) -> torch.Tensor:
        return self.normaliser.normalise(self._to_decoder_frame(points_ego))

    def _denormalise(self, z: torch.Tensor) -> torch.Tensor:
        return self._from_decoder_frame(self.normaliser.denormalise(z))

    def rows(self, features: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Per valid frame: the LLM readout [N, H], the decoder context [N, 1, H] (the paper's h′: the readout as
        one token) and the ego status [N, E], in float32 — what :meth:`heads_from_rows` takes (frames in
        ``frame_mask`` order). With ``state_intent.use_target_point`` the ego rows end with the frame's route
        target point (ego frame) divided by ``target_point_scale_m``: E = ego_dim + 2."""
        readout, _ = self._backbone(features)
        valid = features["frame_mask"]
        readout = readout[valid].float()  # heads run in float32
        ego = features["ego_status"][valid].float()
        si = self.cfg.diffusion.state_intent
        if si.use_target_point:
            if "target_point" not in features:
                raise ValueError("model.diffusion.state_intent.use_target_point needs features['target_point']")
            target = features["target_point"][valid].float() / float(si.target_point_scale_m)
            ego = torch.cat([ego, target], dim=-1)
        return readout, readout[:, None], ego

    def _with_tokens(self, features: dict) -> dict:
        """``features`` with the vision tokens computed once, for the paths that read them besides the Q-Former."""
        if self.heading_head is None and self.drivable_head is None:
            return features
        return {**features, "vision_tokens": self.encode_frames(features)}

    def training_loss(self, features: dict, targets: dict, lambda_action: float) -> dict[str, torch.Tensor]:
        """Weighted loss terms over valid frames (masked frames and waypoints contribute nothing); ``loss`` = sum."""
        features = self._with_tokens(features)
        readout, context, ego = self.rows(features)
        valid = features["frame_mask"]
        actions = self.action_decoder(readout)
        gt, wp_mask = targets["waypoints"][valid].float(), targets["waypoint_mask"][valid]
        lcfg = self.cfg.loss
        out: dict[str, torch.Tensor] = {}
        if self.heading_head is not None:
            # The head learns the window's rotation; the trajectory heads learn the expert's path in the expert's
            # own heading (the rotated targets turned back), which the head's δ̂ turns at inference.
            if "heading_offset" not in targets:
                raise ValueError("model.heading_head needs targets['heading_offset'] (ClipFeatureBuilder.targets)")
            offset = targets["heading_offset"][valid].float()
            out["loss_heading"] = float(self.cfg.heading_head.loss_weight) * self.heading_head.loss(
                features["vision_tokens"][valid], offset)
            gt = turn_points(gt, -offset)
            ego = self._target_point_seen_from(ego, offset)
        ego = self._drop_target_point(ego)
        if self.drivable_head is not None:
            # The grid as the tokens see it: the moved car's (the augmentation moved the grid with the sensors).
            if "road_bev" not in targets:
                raise ValueError("model.drivable_head needs targets['road_bev'] (ClipFeatureBuilder.targets)")
            out["loss_drivable"] = float(self.cfg.drivable_head.loss_weight) * self.drivable_head.loss(
                features["vision_tokens"][valid], targets["road_bev"][valid])
        labels = targets["lateral_action"][valid]
        if self.kind == "diffusion":
            keep = wp_mask.any(dim=-1)
            state = self._state_intent(ego, actions, self._training_belief(actions, labels))
            positive = losses.closest_anchor(self.anchors, gt[keep], wp_mask[keep])
            n = int(keep.sum())
            t = self.schedule.sample_training_timesteps(n, gt.device)
            x0 = self._normalise(self.anchors)[None].expand(n, -1, -1, -1)
            z = self.schedule.clip(self.schedule.add_noise(x0, t, torch.randn_like(x0)))
            layer_outputs = self._decode(self._denormalise(z), t, context[keep],
                                         state[keep] if state is not None else None)
            out.update(losses.planning_loss(layer_outputs, positive, gt[keep], wp_mask[keep], lcfg))
        else:
            reg = self.regression_heads(readout)
            out["loss_wp"] = float(lcfg.regression_lambda_wp) * losses.masked_l1(reg["waypoints"].float(), gt, wp_mask)
            out["loss_end"] = float(lcfg.regression_lambda_end) * losses.action_cross_entropy(
                reg["end_logits"], targets["end_flag"][valid].long())
        action_weight = float(lambda_action) if self.supervises_action_head else 0.0
        out["loss_action"] = action_weight * losses.action_cross_entropy(
            actions["lateral_logits"], labels)
        if "longitudinal_logits" in actions:
            out["loss_longitudinal"] = float(lambda_action) * losses.action_cross_entropy(
                actions["longitudinal_logits"], targets["longitudinal_action"][valid])
        out["loss"] = sum(out.values())
        return out

    def _training_belief(self, actions: dict[str, torch.Tensor], labels: torch.Tensor) -> torch.Tensor:
        """The p̂ the decoder is conditioned on in training (``model.loss``): the action decoder's softmax (with its
        gradient: the trajectory loss through p̂ teaches the head the direction early, results §2), and, on a
        ``belief_teacher_forcing`` share of the frames with a known label, the label's one-hot vector
        (the decoder learns what each intent means even while p̂ is still uninformative)."""
        lcfg = self.cfg.loss
        probs = actions["lateral_logits"].float().softmax(-1)
        share = float(lcfg.get("belief_teacher_forcing", 0.0))
        if share > 0.0:
            known = labels >= 0
            forced = known & (torch.rand(labels.shape, device=labels.device) < share)
            one_hot = torch.nn.functional.one_hot(labels.clamp(min=0), probs.shape[-1]).to(probs.dtype)
            probs = torch.where(forced[:, None], one_hot, probs)
        return probs

    @property
    def supervises_action_head(self) -> bool:
        """Whether the action CE trains the action decoder (:func:`supervises_action_head`)."""
        return supervises_action_head(self.cfg)

    @torch.no_grad()
    def predict(self, features: dict, generator: torch.Generator | None = None,
                last_frame_only: bool = False, lateral_probs: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Trajectory (highest-confidence mode), all modes, mode probabilities and p̂ for every frame.

        ``last_frame_only`` decodes only each clip's newest valid frame (outputs [B, 1, ...]): the closed-loop
        agent drives on that frame alone, and the LLM pass is causal, so its readout is the same either way.
        ``lateral_probs`` ([6], one distribution for every decoded frame) replaces the predicted p̂ wherever the
        decoder is conditioned on it (counterfactual intent: "what would it drive if it meant to turn left?");
        the reported ``action_probs`` are then that distribution.
        Runs in eval mode (no dropout) whatever the module's mode, and restores that mode afterwards.
        """
        if not self.training:  # the agent's case: switching modes walks every submodule (~2.4 ms a call)
            return self._predict(features, generator, last_frame_only, lateral_probs)
        self.eval()
        try:
            return self._predict(features, generator, last_frame_only, lateral_probs)
        finally:
            self.train()

    def inference_rows(self, features: dict, last_frame_only: bool = False) -> HeadInputs:
        """What the heads read at inference, per valid frame (or the last valid frame of each clip): :meth:`rows`,
        with the target point turned by the heading head's −δ̂ as in training, the vision tokens and δ̂. The one
        place that turn is made, for :meth:`predict` and the counterfactual decodes (lad_drive/eval/intent.py)."""
        features = self._with_tokens(features)
        readout, context, ego = self.rows(features)
        valid = features["frame_mask"]
        pick = _last_valid(valid)[valid] if last_frame_only else slice(None)  # one row per clip, or every valid row
        tokens = features["vision_tokens"][valid][pick] if "vision_tokens" in features else None  # the heads' input
        ego = ego[pick]
        delta = None
        if self.heading_head is not None:
            delta = self.heading_head.correction(tokens)
            ego = self._target_point_seen_from(ego, delta)
        return HeadInputs(readout[pick], context[pick], ego, tokens, delta)

    def _predict(self, features: dict, generator: torch.Generator | None, last_frame_only: bool = False,
                 lateral_probs: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        valid = features["frame_mask"]
        inputs = self.inference_rows(features, last_frame_only)
        tokens, delta = inputs.tokens, inputs.delta
        rows = self.heads_from_rows(inputs.readout, inputs.context, inputs.ego, generator, lateral_probs)
        if delta is not None:
            rows["trajectory"], rows["modes"] = turn_points(rows["trajectory"], delta), turn_points(rows["modes"], delta)
            rows["heading_correction"] = delta
        if self.drivable_head is not None and self.drivable_head.filter_modes:
            # After the heading move: the modes are then in the frame of the car the tokens see, as the grid is.
            rows["mode_scores"] = self.drivable_head.filter(tokens, rows["modes"], rows["mode_scores"])
            rows["trajectory"] = _best_mode(rows["modes"], rows["mode_scores"])
        if last_frame_only:
            return {k: v[:, None] for k, v in rows.items()}
        return {k: _scatter_rows(v, valid) for k, v in rows.items()}

    def heads_from_rows(self, readout: torch.Tensor, context: torch.Tensor, ego: torch.Tensor,
                        generator: torch.Generator | None = None,
                        lateral_probs: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """Inference of the heads on N valid-frame rows: readout [N, H], decoder context [N, M, H], ego [N, E].

        This is everything after the LLM (action decoder, two DDIM updates or the regression heads), the part
        ``benchmarks/decoder_latency.py`` times. ``lateral_probs``: see :meth:`predict`.
        """
        actions = self.action_decoder(readout)
        probs = actions["lateral_logits"].float().softmax(-1)
        if lateral_probs is not None:
            lateral_probs = torch.as_tensor(lateral_probs, dtype=probs.dtype, device=probs.device)
            if lateral_probs.shape != probs.shape[-1:]:
                raise ValueError(f"lateral_probs must have shape [{probs.shape[-1]}], got {list(lateral_probs.shape)}")
            probs = lateral_probs.expand_as(probs)
        rows: dict[str, torch.Tensor] = {"action_probs": probs}
        if "longitudinal_logits" in actions:
            rows["longitudinal_probs"] = actions["longitudinal_logits"].float().softmax(-1)
        if self.kind == "diffusion":
            modes, logits = self._sample(context, self._state_intent(ego, actions, probs), generator)
            rows["modes"], rows["mode_scores"] = modes, logits.softmax(-1)
        else:
            rows["modes"] = self.regression_heads(readout)["waypoints"].float()[:, None]
            rows["mode_scores"] = rows["modes"].new_ones(rows["modes"].shape[:2])
        rows["trajectory"] = _best_mode(rows["modes"], rows["mode_scores"])
        return rows

    def _sample(self, context, state, generator):
        """Two DDIM updates from the anchors noised at t_trunc; returns the last decoder call's modes and logits."""
        n = context.shape[0]
        x0 = self._normalise(self.anchors)[None].expand(n, -1, -1, -1)
        if self.deterministic:
            noise = torch.zeros_like(x0)
        else:
            if generator is None:
                generator = torch.Generator(device="cpu").manual_seed(self.inference_seed)
            noise = torch.randn(x0.shape, generator=generator, device=generator.device).to(x0)
        steps = self.schedule.inference_timesteps()
        t0 = torch.full((n,), steps[0][0], dtype=torch.long, device=x0.device)
        z = self.schedule.clip(self.schedule.add_noise(x0, t0, noise))
        for t, t_next in steps:
            t_row = torch.full((1,), t, dtype=torch.long, device=x0.device)  # one timestep row serves every frame
            points, logits = self._decode(self._denormalise(z), t_row, context, state)[-1]
            z = self.schedule.ddim_update(self._normalise(points), z, t, t_next)
        return points, logits

    def hyperparameters(self) -> dict:
        """What a checkpoint needs to rebuild this model: the resolved model config and the tokenizer JSON."""
        return {"model_cfg": OmegaConf.to_container(self.cfg, resolve=True),
                "tokenizer": self.tokenizer.to_json_dict() if self.tokenizer is not None else None}


def supervises_action_head(model_cfg) -> bool:
    """Whether the action CE trains the action decoder: ``model.action_decoder.supervised`` (auto: only where
    p̂ conditions the decoder; a row without "Lat. Act." has no use for it and must not train it). A function of
    the model config alone, so a study reads it from a run's resolved config without building the model."""
    setting = OmegaConf.select(model_cfg, "action_decoder.supervised", default="auto")
    if setting == "auto":
        return OmegaConf.select(model_cfg, "kind", default="diffusion") == "diffusion" and bool(
            OmegaConf.select(model_cfg, "diffusion.state_intent.use_lateral", default=True))
    return bool(setting)


def _is_frozen(module: nn.Module) -> bool:
    return not any(p.requires_grad for p in module.parameters())


def _best_mode(modes: torch.Tensor, scores: torch.Tensor) -> torch.Tensor:
    """[N, T, 2]: each row's highest-scored mode of ``modes`` [N, K, T, 2] (``scores`` [N, K])."""
    best = scores.argmax(-1)
    return modes[torch.arange(best.shape[0], device=best.device), best]


def _last_valid(valid: torch.Tensor) -> torch.Tensor:
    """Bool [B, T]: True at each clip's newest valid frame (every clip must have one)."""
    if not bool(valid.any(dim=1).all()):
        raise ValueError("last_frame_only needs at least one valid frame per clip")
    index = torch.arange(valid.shape[1], device=valid.device).expand_as(valid)
    last = torch.where(valid, index, -1).amax(dim=1, keepdim=True)
    return index == last


def _scatter_rows(rows: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    out = rows.new_zeros((*valid.shape, *rows.shape[1:]))
    out[valid] = rows
    return out
