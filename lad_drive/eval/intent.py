"""Does the model act on intent? Two open-loop checks on the validation clips (``make train``'s summary.json).

* **Counterfactual spread**: at frames within ``junction_radius_m`` of a junction, the trajectory is decoded once
  per lateral action with p̂ := that action's one-hot vector; the spread of a frame is the largest distance
  between the six 2.5 s endpoints. Its median over those frames says whether the diffusion decoder listens to p̂
  (0 m: it ignores it).
* **Instruction-flip rate**: at frames labelled LEFT or RIGHT under an instruction for a junction where both turns
  exist (4-way intersections and T-junctions), the instruction is replaced by its mirror (left <-> right, same
  template) and the share of frames whose argmax p̂ becomes the opposite turn is counted. It says whether the
  direction in the instruction reaches p̂; ``instruction_flip_by_wording`` splits it by instruction text (an
  unseen wording is where a small data set fails it, docs/results.md §16).

Both use the same windows, features and diffusion seeds as the open-loop evaluation.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lad_drive.constants import LATERAL_ACTION_INDEX, NUM_LATERAL_ACTIONS
from lad_drive.errors import ConfigError

LEFT, RIGHT = LATERAL_ACTION_INDEX["LEFT"], LATERAL_ACTION_INDEX["RIGHT"]
# Instruction rules whose junction has both a left and a right turn (LMDrive Turn-02/03: 4-way, Turn-04: T).
BOTH_TURNS_RULES = re.compile(r"^Turn-0[234]-[LR]")
_SIDE_WORDS = re.compile(r"\b(left|right|Left|Right|LEFT|RIGHT)\b")
_WORD_MIRROR = {"left": "right", "right": "left", "Left": "Right", "Right": "Left", "LEFT": "RIGHT", "RIGHT": "LEFT"}


def mirror_instruction(text: str) -> str:
    """The same instruction for the other side: every 'left' becomes 'right' and back (case kept)."""
    return _SIDE_WORDS.sub(lambda m: _WORD_MIRROR[m.group(0)], text)


def endpoint_spread(endpoints: torch.Tensor) -> torch.Tensor:
    """[N, A, 2] endpoints (one per forced action) -> [N] largest pairwise distance."""
    return torch.cdist(endpoints, endpoints).flatten(1).max(dim=1).values


def tally_by_wording(by_wording: dict, infos: list[dict], valid: torch.Tensor, chosen: torch.Tensor,
                     flipped: torch.Tensor) -> None:
    """Add one batch's flip-test frames to ``by_wording`` (instruction text -> mirrored text, frames, flips).
    ``valid``: [B, T] frame mask; ``chosen`` / ``flipped``: one bool per valid frame (row-major, as ``x[valid]``)."""
    sample = torch.arange(valid.shape[0])[:, None].expand_as(valid)[valid]
    for i in sample[chosen].unique().tolist():
        frames = chosen & (sample == i)
        entry = by_wording.setdefault(infos[i]["instruction"], {"mirrored": infos[i]["mirrored"], "frames": 0,
                                                               "flips": 0})
        entry["frames"] += int(frames.sum())
        entry["flips"] += int(flipped[frames].sum())


def _batches(data_cfg, builder, batch_size: int, table) -> Iterator[tuple[dict, list[dict]]]:
    """(collated batch, per-sample info) over the validation windows, with the mirrored instruction per sample."""
    import webdataset as wds

    from lad_drive.data.collate import collate_clips
    from lad_drive.data.datamodule import ClipDataModule

    datamodule = ClipDataModule(data_cfg, builder.tokenizer)  # the clip or feature-cache shards, as evaluated
    datamodule.setup("validate")
    samples, infos = [], []
    for raw in wds.WebDataset(datamodule.val_urls, shardshuffle=False, empty_check=False):
        clip = datamodule.decode(raw)
        rule = table.rule(int(clip["instruction_id"])) if clip["instruction_id"] >= 0 else ""
        for _, window in builder.window_clips(clip):
            mirrored = dict(window, instruction=mirror_instruction(str(window["instruction"])))
            samples.append((builder.sample(window), builder.sample(mirrored)))
            infos.append({"rule": rule, "junction_distance": np.asarray(window["junction_distance"], np.float64),
                          "instruction": str(window["instruction"]), "mirrored": mirrored["instruction"]})
            if len(samples) == batch_size:
                yield _collate(samples, builder, collate_clips), infos
                samples, infos = [], []
    if samples:
        yield _collate(samples, builder, collate_clips), infos


def _collate(samples, builder, collate_clips) -> dict:
    return {"original": collate_clips([a for a, _ in samples], builder.pad_token_id),
            "mirrored": collate_clips([b for _, b in samples], builder.pad_token_id)}


@torch.no_grad()
def intent_metrics(model, data_cfg, seed: int = 0, junction_radius_m: float = 20.0, batch_size: int = 8,
                   max_batches: int | None = None) -> dict[str, Any]:
    """``{"counterfactual_spread_m", "instruction_flip_rate", ...counts}`` of a trained model on its val clips."""
    from lad_drive.data.features import ClipFeatureBuilder
    from lad_drive.data.instructions import InstructionTable

    model.eval()
    builder = ClipFeatureBuilder(data_cfg.features, model.tokenizer, train=False)
    table = InstructionTable.load()
    spreads: list[float] = []
    flips = flip_frames = 0
    by_wording: dict[str, dict[str, Any]] = {}  # the flip test per instruction text: which wordings fail
    for b, (batch, infos) in enumerate(_batches(data_cfg, builder, batch_size, table)):
        if max_batches is not None and b >= int(max_batches):
            break
        features, targets = batch["original"]["features"], batch["original"]["targets"]
        valid = features["frame_mask"]
        distance = torch.full(valid.shape, float("inf"), dtype=torch.float64)
        both_turns = torch.zeros(valid.shape, dtype=torch.bool)
        for i, info in enumerate(infos):
            n = len(info["junction_distance"])
            distance[i, :n] = torch.from_numpy(np.nan_to_num(info["junction_distance"], nan=np.inf))
            both_turns[i, :n] = bool(BOTH_TURNS_RULES.match(info["rule"]))
        if model.kind == "diffusion":
            near = (distance <= junction_radius_m)[valid]
            if near.any():
                inputs = model.inference_rows(features)  # the ego rows as predict gives them to the heads
                readout, context, ego = inputs.readout[near], inputs.context[near], inputs.ego[near]
                endpoints = []
                for action in range(NUM_LATERAL_ACTIONS):
                    forced = torch.nn.functional.one_hot(torch.tensor(action), NUM_LATERAL_ACTIONS).float()
                    generator = torch.Generator().manual_seed(int(seed) + b)
                    rows = model.heads_from_rows(readout, context, ego, generator, forced)
                    endpoints.append(rows["trajectory"][:, -1])
                spreads += endpoint_spread(torch.stack(endpoints, dim=1)).tolist()
        labels = targets["lateral_action"]
        turn = valid & both_turns & ((labels == LEFT) | (labels == RIGHT))
        if turn.any():
            mirrored = batch["mirrored"]["features"]
            readout, _, _ = model.rows(mirrored)
            probs = model.action_decoder(readout)["lateral_logits"].argmax(-1)
            opposite = torch.where(labels[valid] == LEFT, RIGHT, LEFT)
            chosen = turn[valid]
            flipped = probs == opposite
            flips += int(flipped[chosen].sum())
            flip_frames += int(chosen.sum())
            tally_by_wording(by_wording, infos, valid, chosen, flipped)
    if not spreads and not flip_frames and model.kind == "diffusion":
        raise ConfigError(f"no validation frame within {junction_radius_m} m of a junction in {data_cfg.val_urls}")
    return {
        "counterfactual_spread_m": float(np.median(spreads)) if spreads else float("nan"),
        "counterfactual_frames": len(spreads),
        "instruction_flip_rate": flips / flip_frames if flip_frames else float("nan"),
        "instruction_flip_frames": flip_frames,
        "instruction_flip_by_wording": dict(sorted(by_wording.items())),
        "junction_radius_m": float(junction_radius_m),
    }


def evaluate_intent(ckpt: str | Path, junction_radius_m: float = 20.0, max_batches: int | None = None) -> dict:
    """:func:`intent_metrics` of a checkpoint on the validation shards it was trained with."""
    from omegaconf import OmegaConf

    from lad_drive.models.trained import load_model_from_checkpoint

    model, hparams = load_model_from_checkpoint(ckpt)
    run_cfg = OmegaConf.create(hparams.get("run_config") or {})
    if "data" not in run_cfg:
        raise ConfigError(f"checkpoint {ckpt} carries no data config; retrain with lad-train")
    seed = int((hparams.get("training_cfg") or {}).get("eval_seed", 0))
    return intent_metrics(model, run_cfg.data, seed=seed, junction_radius_m=junction_radius_m,
                          max_batches=max_batches)
