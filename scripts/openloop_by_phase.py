"""Open-loop error by phase of the manoeuvre: approaching a junction, inside it, elsewhere — per lateral label.

The closed loop cuts or over-turns corners (docs/results.md §7) while the overall ADE looks fine; this splits the
validation frames of a checkpoint by where the car is (``is_junction``; ``junction_distance`` ahead within
``--approach`` metres) and by the frame's lateral label, and reports the 2.5 s endpoint error and its signed
lateral part (prediction − expert in the ego frame's y, left positive: negative on a RIGHT turn = turning too far
right or too early).

    python scripts/openloop_by_phase.py CKPT [--approach 20]
"""

from __future__ import annotations

import argparse
from collections import defaultdict

import numpy as np
import torch
from omegaconf import OmegaConf

from lad_drive.constants import LATERAL_ACTIONS
from lad_drive.data.datamodule import ClipDataModule
from lad_drive.eval.openloop import eval_data_config
from lad_drive.models.trained import load_model_from_checkpoint


def phase_targets(clip, num_frames: int) -> dict[str, torch.Tensor]:
    """Per frame: inside a junction, and the distance to the next one (NaN when none is known)."""
    inside = np.asarray(clip.get("is_junction", np.zeros(num_frames)), dtype=bool)[:num_frames]
    distance = np.asarray(clip.get("junction_distance", np.full(num_frames, np.nan)), dtype=np.float32)[:num_frames]
    return {"is_junction": torch.from_numpy(inside.copy()), "junction_distance": torch.from_numpy(distance.copy())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--approach", type=float, default=20.0, help="metres before a junction that count as approach")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    model, hparams = load_model_from_checkpoint(args.checkpoint)
    data_cfg = eval_data_config(OmegaConf.create(hparams.get("run_config") or {}), None, None)
    datamodule = ClipDataModule(data_cfg, model.tokenizer, seed=args.seed, extra_targets=phase_targets)
    datamodule.setup("validate")
    groups: dict[tuple[str, str], list[tuple[float, float]]] = defaultdict(list)
    for i, batch in enumerate(datamodule.val_dataloader()):
        with torch.no_grad():
            pred = model.predict(batch["features"], generator=torch.Generator().manual_seed(args.seed + i))
        t = batch["targets"]
        valid = batch["features"]["frame_mask"] & t["waypoint_mask"][..., -1] & (t["lateral_action"] >= 0)
        end_err = pred["trajectory"][..., -1, :].float() - t["waypoints"][..., -1, :]
        distance = torch.nan_to_num(t["junction_distance"], nan=float("inf"))
        phase = np.where(t["is_junction"].numpy(), "inside", np.where((distance > 0).numpy() & (distance <= args.approach).numpy(), "approach", "elsewhere"))
        for b, f in valid.nonzero().tolist():
            label = LATERAL_ACTIONS[int(t["lateral_action"][b, f])]
            groups[(phase[b, f], label)].append((float(end_err[b, f].norm()), float(end_err[b, f, 1])))
    print(f"{'phase':10s} {'label':16s} {'frames':>6s} {'endpoint m':>10s} {'signed lateral m':>17s}")
    for (phase, label), rows in sorted(groups.items()):
        a = np.array(rows)
        print(f"{phase:10s} {label:16s} {len(a):6d} {a[:, 0].mean():10.2f} {a[:, 1].mean():+17.2f}")


if __name__ == "__main__":
    main()
