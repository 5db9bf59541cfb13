"""Is the car's offset from the lane centre visible in the packed front camera at all?

A standalone probe, independent of the encoder pretraining: small CNNs like the small encoder's camera branch,
trained on every frame's front view (as packed) to regress the route's lateral offset at 0 m and 5 m along it
(``route_ahead``, ego frame). Compared against the constant predictor (the training median), overall and on the
frames more than ``--big`` metres off the centre. docs/results.md §7 reads it.

    python scripts/lane_offset_probe.py DATA_DIR/embedded/shards --epochs 30
"""

from __future__ import annotations

import argparse
import glob
import time

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from lad_drive.data.reader import read_clips


def load(shards: str, split: str) -> tuple[torch.Tensor, torch.Tensor]:
    """Front images [N, 3, H, W] in [0, 1] and the lateral offsets [N, 2] at 0 m and 5 m of every planned frame."""
    images, offsets = [], []
    for clip in read_clips(sorted(glob.glob(f"{shards}/{split}-*.tar"))):
        ahead = clip["route_ahead"][:, :2]
        known = np.isfinite(ahead).all(axis=(1, 2))
        images.append(clip["rgb_front"][known])
        offsets.append(ahead[known][..., 1])
    x = torch.from_numpy(np.concatenate(images)).permute(0, 3, 1, 2).float() / 255.0
    return x, torch.from_numpy(np.concatenate(offsets)).float()


class OffsetProbe(nn.Module):
    """The small encoder's camera CNN, then either its average pooling to ``grid`` x ``grid`` or the whole map."""

    def __init__(self, grid: int | None):
        super().__init__()
        self.grid = grid
        self.cnn = nn.Sequential(nn.Conv2d(3, 16, 5, 4, 2), nn.GELU(), nn.Conv2d(16, 32, 3, 2, 1), nn.GELU(),
                                 nn.Conv2d(32, 64, 3, 2, 1), nn.GELU(), nn.Conv2d(64, 64, 1))
        self.head = nn.LazyLinear(128)
        self.out = nn.Linear(128, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        maps = self.cnn(x)
        if self.grid:
            maps = F.adaptive_avg_pool2d(maps, self.grid)
        return self.out(F.gelu(self.head(maps.flatten(1))))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("shards", help="a shard folder (train-*.tar, val-*.tar)")
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--big", type=float, default=0.2, help="offset (m) above which a frame counts as off-centre")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    x_train, y_train = load(args.shards, "train")
    x_val, y_val = load(args.shards, "val")
    constant = y_train.median(0).values
    big = y_val[:, 0].abs() > args.big
    print(f"frames: {len(x_train)} train, {len(x_val)} val ({int(big.sum())} more than {args.big} m off); "
          f"|offset| p50 / p90 {np.percentile(y_train[:, 0].abs(), [50, 90]).round(3).tolist()} m")
    print(f"{'probe':24s} {'MAE 0 m':>8s} {'MAE 5 m':>8s} {'off-centre 0 m':>15s} {'corr 0 m':>9s} {'time':>6s}")
    c_all, c_big = (y_val - constant).abs().mean(0), (y_val - constant)[big].abs().mean(0)
    print(f"{'constant (train median)':24s} {c_all[0]:8.3f} {c_all[1]:8.3f} {c_big[0]:15.3f} {'':>9s}")
    for name, grid in (("pooled 2 x 2 (encoder)", 2), ("whole map", None)):
        torch.manual_seed(args.seed)
        probe = OffsetProbe(grid)
        probe(x_train[:1])  # materialise the lazy layer before the optimiser sees the parameters
        optimiser = torch.optim.AdamW(probe.parameters(), 1e-3)
        start = time.time()
        for _ in range(args.epochs):
            for batch in torch.randperm(len(x_train)).split(64):
                loss = F.l1_loss(probe(x_train[batch]), y_train[batch])
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
        with torch.no_grad():
            pred = probe(x_val)
        err = (pred - y_val).abs()
        corr = float(np.corrcoef(pred[:, 0].numpy(), y_val[:, 0].numpy())[0, 1])
        print(f"{name:24s} {err[:, 0].mean():8.3f} {err[:, 1].mean():8.3f} {err[big, 0].mean():15.3f} {corr:9.2f} "
              f"{time.time() - start:5.0f}s")


if __name__ == "__main__":
    main()
