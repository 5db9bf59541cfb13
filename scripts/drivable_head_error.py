"""How well a checkpoint's drivable head (``model.drivable_head``) reads the drivable area, against the constant
predictor.

On every validation frame of the checkpoint's own data: the cell accuracy and the IoU of the road cells of the
head's grid (probability >= its threshold) against the recorded ``road_bev``, beside those of the training frames'
per-cell majority (what a head that reads nothing learns); and the same within 12 m ahead of the car, where the
modes' waypoints fall. docs/results.md §13 reads it.

    python scripts/drivable_head_error.py OUT/tiny/checkpoints/last.ckpt DATA/embedded/shards
"""

from __future__ import annotations

import argparse
import glob

import numpy as np
import torch
from omegaconf import OmegaConf

from lad_drive.constants import ROAD_BEV_CELLS, ROAD_BEV_HI, ROAD_BEV_LO
from lad_drive.data.datamodule import ClipDataModule
from lad_drive.data.frames import grid_centres
from lad_drive.data.reader import read_clips
from lad_drive.eval.openloop import eval_data_config
from lad_drive.models.trained import load_model_from_checkpoint


def scores(predicted: np.ndarray, truth: np.ndarray, cells: np.ndarray) -> tuple[float, float]:
    """(cell accuracy, road IoU) of boolean grids [F, C, C] over the known cells within ``cells`` [C, C]."""
    known = np.isfinite(truth) & cells[None]
    road = truth > 0.5
    accuracy = float((predicted == road)[known].mean())
    iou = float((predicted & road & known).sum() / max(((predicted | road) & known).sum(), 1))
    return accuracy, iou


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ckpt", help="a lad-train checkpoint trained with model.drivable_head.enabled=true")
    parser.add_argument("shards", help="its shard folder (train-*.tar for the majority, the checkpoint's val shards)")
    parser.add_argument("--near", type=float, default=12.0, help="metres ahead that count as where the modes go")
    args = parser.parse_args()
    torch.set_num_threads(1)
    model, hparams = load_model_from_checkpoint(args.ckpt)
    if model.drivable_head is None:
        raise SystemExit(f"{args.ckpt} has no drivable head (model.drivable_head.enabled=false)")
    model.eval()
    train = np.concatenate([c["road_bev"] for c in read_clips(sorted(glob.glob(f"{args.shards}/train-*.tar")),
                                                                decode=False)])
    majority = np.nanmean(train, axis=0) >= 0.5
    data_cfg = eval_data_config(OmegaConf.create(hparams.get("run_config") or {}), None, 4)
    datamodule = ClipDataModule(data_cfg, model.tokenizer, seed=0)
    datamodule.setup("validate")
    ours, truth = [], []
    with torch.no_grad():
        for batch in datamodule.val_dataloader():
            valid = batch["features"]["frame_mask"]
            probs = model.drivable_head(model.encode_frames(batch["features"])[valid]).sigmoid()
            ours.append((probs >= model.drivable_head.threshold).numpy())
            truth.append(batch["targets"]["road_bev"][valid].numpy())
    ours, truth = np.concatenate(ours), np.concatenate(truth)
    x = grid_centres(ROAD_BEV_LO, ROAD_BEV_HI, ROAD_BEV_CELLS)[:, 0, 0]  # each row's forward distance
    everywhere = np.ones((ROAD_BEV_CELLS, ROAD_BEV_CELLS), bool)
    near = ((x >= 0) & (x < args.near))[:, None] & everywhere
    constant = np.broadcast_to(majority, truth.shape)
    print(f"{len(truth)} validation frames; road share {np.nanmean(truth):.3f}")
    print("| cells | accuracy (head / constant) | road IoU (head / constant) |\n|---|---|---|")
    for name, cells in (("all", everywhere), (f"0-{args.near:g} m ahead", near)):
        (a, i), (ca, ci) = scores(ours, truth, cells), scores(constant, truth, cells)
        print(f"| {name} | {a:.3f} / {ca:.3f} | {i:.3f} / {ci:.3f} |")


if __name__ == "__main__":
    main()
