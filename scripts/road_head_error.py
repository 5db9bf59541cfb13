"""How well a checkpoint's road head (``model.road_head``) reads the route ahead, against the constant predictor.

Per point of ROUTE_AHEAD_M: the mean absolute lateral (y) and forward (x) error on every validation frame of the
checkpoint's own data, beside the error of the training frames' median route (what a head that reads nothing
learns); and on the frames whose 20 m point lies more than ``--far`` metres from that median (bends and turns,
where the decoder would need the head), and on the frames with no junction within ``--junction`` metres (the
road's own shape, which the head could know without the instruction). docs/results.md §12 reads it.

    python scripts/road_head_error.py OUT/tiny/checkpoints/last.ckpt DATA/embedded/shards
"""

from __future__ import annotations

import argparse
import glob

import numpy as np
import torch
from omegaconf import OmegaConf

from lad_drive.constants import ROUTE_AHEAD_M
from lad_drive.data.datamodule import ClipDataModule
from lad_drive.data.reader import read_clips
from lad_drive.eval.openloop import eval_data_config
from lad_drive.models.trained import load_model_from_checkpoint


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ckpt", help="a lad-train checkpoint trained with model.road_head.enabled=true")
    parser.add_argument("shards", help="its shard folder (train-*.tar for the median, the checkpoint's val shards)")
    parser.add_argument("--far", type=float, default=2.0, help="metres from the median 20 m point that count as a bend")
    parser.add_argument("--junction", type=float, default=25.0, help="no junction within this many metres: open road")
    args = parser.parse_args()
    torch.set_num_threads(1)
    model, hparams = load_model_from_checkpoint(args.ckpt)
    if model.road_head is None:
        raise SystemExit(f"{args.ckpt} has no road head (model.road_head.enabled=false)")
    model.eval()
    data_cfg = eval_data_config(OmegaConf.create(hparams.get("run_config") or {}), None, 4)
    datamodule = ClipDataModule(data_cfg, model.tokenizer, seed=0)
    datamodule.setup("validate")
    train = np.concatenate([c["route_ahead"] for c in read_clips(sorted(glob.glob(f"{args.shards}/train-*.tar")))])
    median = np.nanmedian(train, axis=0)
    val_clips = {c["key"]: c for c in read_clips(sorted(glob.glob(f"{args.shards}/val-*.tar")))}
    ours, constant, junction = [], [], []
    with torch.no_grad():
        for batch in datamodule.val_dataloader():
            valid = batch["features"]["frame_mask"]
            predicted = model.road_head(model.encode_frames(batch["features"])[valid]).numpy()
            truth = batch["targets"]["route_ahead"][valid].numpy()
            ours.append(np.abs(predicted - truth))
            constant.append(np.abs(median[None] - truth))
            for row, key in enumerate(batch["keys"]):  # a window's key is <clip key>_w<first frame>
                clip_key, start = (key, 0) if key in val_clips else (key.rsplit("_w", 1)[0], int(key.rsplit("_w", 1)[1]))
                frames = int(valid[row].sum())
                junction.append(np.asarray(val_clips[clip_key]["junction_distance"][start:start + frames]))
    e, c = np.concatenate(ours), np.concatenate(constant)
    print(f"{len(e)} validation frames; |error| (road head / constant predictor), metres")
    print("| point | lateral | forward |\n|---|---|---|")
    for i, metres in enumerate(ROUTE_AHEAD_M):
        print(f"| {metres:.0f} m | {np.nanmean(e[:, i, 1]):.2f} / {np.nanmean(c[:, i, 1]):.2f} | "
              f"{np.nanmean(e[:, i, 0]):.2f} / {np.nanmean(c[:, i, 0]):.2f} |")
    bend = np.abs(np.nan_to_num(c[:, -1, 1])) > args.far
    print(f"bends ({int(bend.sum())} frames, 20 m point > {args.far} m from the median): lateral error at "
          f"{ROUTE_AHEAD_M[-1]:.0f} m {np.nanmean(e[bend, -1, 1]):.2f} / {np.nanmean(c[bend, -1, 1]):.2f}")
    open_road = ~(np.concatenate(junction) < args.junction)  # NaN (no junction ahead) counts as open road
    print(f"open road ({int(open_road.sum())} frames, no junction within {args.junction:g} m): lateral error "
          + ", ".join(f"{m:g} m {np.nanmean(e[open_road, i, 1]):.2f} / {np.nanmean(c[open_road, i, 1]):.2f}"
                      for i, m in enumerate(ROUTE_AHEAD_M)))


if __name__ == "__main__":
    main()
