"""Does the model see the road's direction? Its trajectory's response to a car turned off the road, open loop.

Closed loop, a car that has turned a few degrees off its lane keeps drawing "straight ahead" in its own frame and
leaves the road (docs/results.md §8). This turns every validation clip by δ (lad_drive/data/yaw_rotation.py: the
exact sensor rotation, and the expert's path seen from the turned car) and compares, on lane-following frames away
from junctions, how far the predicted 2.5 s endpoint moves sideways against how far the expert's moves: a response
of 1 means the model steers back exactly as the expert's path asks, 0 that it ignores the turn. The diffusion noise
is the same for every δ (paired). Last line: how far the endpoints move when every camera is black (0 = the
trajectory does not come from the images).

    python scripts/heading_response.py CKPT [--offsets -8 -4 4 8] [--yaw-history -8 8] [--probe 8] [--decompose 8]

``--yaw-history``: the sensors unchanged, but the ego status says the car has turned by δ over its window (a
linear ramp of the yaw): how much of the trajectory follows the car's own recent turning rather than the road
(a copycat loop closed loop: a drift the model continues). ``--probe δ``: where the turn is lost — at each stage
(encoder tokens, Q-Former tokens, LLM readout) how much ±δ moves the representation against its spread over
frames, and whether a linear probe can still tell +δ from −δ. ``--decompose δ``: the response to the LiDAR turned
alone, the cameras alone, and the cameras' replicated border alone (an artefact of the augmentation).
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import torch
from omegaconf import OmegaConf
from openloop_by_phase import phase_targets  # the per-frame is_junction target (scripts/ is on the path)

from lad_drive.constants import LATERAL_ACTION_INDEX
from lad_drive.data.datamodule import ClipDataModule
from lad_drive.data.reader import decode_clip
from lad_drive.data.shards import ShardManifest
from lad_drive.data.yaw_rotation import camera_sizes_of_shards, rotate_clip, rotate_images, view_focal_lengths
from lad_drive.eval.openloop import eval_data_config
from lad_drive.models.trained import load_model_from_checkpoint


def lane_following_frames(model, data_cfg, decode, seed: int):
    """Per validation batch: (batch, its lane-following frames outside junctions [B, T] bool) — the frames every
    measurement here is taken on."""
    datamodule = ClipDataModule(data_cfg, model.tokenizer, seed=seed, decode=decode, extra_targets=phase_targets)
    datamodule.setup("validate")
    for batch in datamodule.val_dataloader():
        t = batch["targets"]
        yield batch, (batch["features"]["frame_mask"] & t["waypoint_mask"][..., -1] & ~t["is_junction"]
                      & (t["lateral_action"] == LATERAL_ACTION_INDEX["LANEFOLLOW"]))


def endpoints(model, data_cfg, decode, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Predicted and expert 2.5 s endpoint y (m, left +) of every lane-following frame outside junctions."""
    pred_y, true_y = [], []
    for i, (batch, keep) in enumerate(lane_following_frames(model, data_cfg, decode, seed)):
        with torch.no_grad():
            pred = model.predict(batch["features"], generator=torch.Generator().manual_seed(seed + i))
        pred_y.append(pred["trajectory"][..., -1, 1].float()[keep].numpy())
        true_y.append(batch["targets"]["waypoints"][..., -1, 1][keep].numpy())
    return np.concatenate(pred_y), np.concatenate(true_y)


def stage_features(model, data_cfg, decode, seed: int) -> dict[str, np.ndarray]:
    """The same frames' representation at each stage of the model: encoder tokens, Q-Former tokens, LLM readout
    (each flattened per frame)."""
    out: dict[str, list[np.ndarray]] = {"encoder tokens": [], "Q-Former tokens": [], "LLM readout": []}
    for batch, keep in lane_following_frames(model, data_cfg, decode, seed):
        features = batch["features"]
        with torch.no_grad():
            tokens = model.encode_frames(features)
            queries = model.frame_queries({**features, "vision_tokens": tokens})
            readout, _ = model.llm(features["instruction_ids"], features["instruction_mask"], queries,
                                   features["frame_mask"])
        for name, value in zip(out, (tokens, queries, readout)):
            out[name].append(value.float()[keep].flatten(1).numpy())
    return {name: np.concatenate(parts) for name, parts in out.items()}


def probe(plain: np.ndarray, left: np.ndarray, right: np.ndarray, ridge: float = 1.0) -> tuple[float, float]:
    """(sensitivity, probe accuracy) of one stage: the turn's effect ‖f(+δ) − f(−δ)‖ over the spread of f across
    frames, and a ridge classifier's held-out accuracy at telling +δ from −δ (first half of the frames to fit,
    second half to test)."""
    spread = float(np.linalg.norm(plain - plain.mean(0), axis=1).mean()) + 1e-12
    sensitivity = float(np.linalg.norm(left - right, axis=1).mean()) / spread
    half = len(plain) // 2
    mean, scale = plain.mean(0), plain.std(0) + 1e-6
    x = (np.concatenate([left, right]) - mean) / scale
    y = np.concatenate([np.ones(len(left)), -np.ones(len(right))])
    fit = np.concatenate([np.arange(half), len(left) + np.arange(half)])
    test = np.setdiff1d(np.arange(len(x)), fit)
    xf = np.c_[x[fit], np.ones(len(fit))]
    w = np.linalg.solve(xf.T @ xf + ridge * len(fit) * np.eye(xf.shape[1]), xf.T @ y[fit])
    accuracy = float(np.mean(np.sign(np.c_[x[test], np.ones(len(test))] @ w) == y[test]))
    return sensitivity, accuracy


def decompose(model, data_cfg, focal, degrees: float, base_pred, base_true, seed: int) -> None:
    """The endpoint's response to a turn by ``degrees`` from the LiDAR alone, the cameras alone, and the cameras'
    border alone. The last keeps every camera's content where it was but leaves the replicated border that a turn
    by −``degrees`` leaves (turned there and back): a model that follows it reads the augmentation's artefact, which
    a real turn of the car never shows."""
    delta = math.radians(degrees)

    def lidar_only(raw):
        clip = decode_clip(raw)
        cameras = {k: v for k, v in clip.items() if k.startswith("rgb_")}
        # Turned without its images (no warps to throw away), which then come back as they were.
        return {**rotate_clip({k: v for k, v in clip.items() if k not in cameras}, delta, focal), **cameras}

    def cameras_only(raw):
        clip = decode_clip(raw)
        turned = rotate_clip(clip, delta, focal)
        return {**turned, "lidar": clip["lidar"]}

    def border_only(raw):
        clip = dict(decode_clip(raw))
        for key in [k for k in clip if k.startswith("rgb_")]:
            there = rotate_images(np.asarray(clip[key]), delta, focal[key[len("rgb_"):]])
            clip[key] = rotate_images(there, -delta, focal[key[len("rgb_"):]])
        return clip

    full_back, _ = endpoints(model, data_cfg, lambda raw: rotate_clip(decode_clip(raw), -delta, focal), seed)
    back_shift = float(np.mean(full_back - base_pred))
    print(f"{'turned':>34s} {'expert shift m':>15s} {'model shift m':>14s} {'response':>9s}   (δ = {degrees:+g} deg)")
    for name, decode in (("LiDAR only (cameras as they were)", lidar_only), ("cameras only (LiDAR as it was)",
                                                                                cameras_only)):
        pred, true = endpoints(model, data_cfg, decode, seed)
        expert_shift, model_shift = float(np.mean(true - base_true)), float(np.mean(pred - base_pred))
        print(f"{name:>34s} {expert_shift:+15.2f} {model_shift:+14.2f} {model_shift / expert_shift:9.2f}")
    pred, _ = endpoints(model, data_cfg, border_only, seed)
    model_shift = float(np.mean(pred - base_pred))
    print(f"{'camera border only (there and back)':>34s} {0.0:+15.2f} {model_shift:+14.2f}   "
          f"= {model_shift / back_shift:+.2f} of the model's shift for a real turn by {-degrees:+g} deg "
          f"({back_shift:+.2f} m)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--offsets", type=float, nargs="+", default=[-8.0, -4.0, 4.0, 8.0], help="degrees, + = left")
    parser.add_argument("--fov", type=float, default=100.0, help="the raw cameras' horizontal FOV (degrees)")
    parser.add_argument("--yaw-history", type=float, nargs="*", default=[], help="degrees turned over the window")
    parser.add_argument("--probe", type=float, default=None, metavar="DEG",
                        help="also say at which stage the model loses a turn by DEG: sensitivity and probe accuracy")
    parser.add_argument("--decompose", type=float, default=None, metavar="DEG",
                        help="also turn only the LiDAR, only the cameras, and only the cameras' replicated border "
                             "(cameras turned by DEG and back): what the response is made of")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    model, hparams = load_model_from_checkpoint(args.checkpoint)
    run_cfg = OmegaConf.create(hparams.get("run_config") or {})
    shards_dir = str(run_cfg.data.shards_dir)
    sizes = camera_sizes_of_shards(shards_dir)
    # The clip shards, not the feature cache: the sensors are rotated before the (frozen) encoder sees them.
    val = ShardManifest.load(shards_dir).splits["val"]["shards"]
    data_cfg = eval_data_config(run_cfg, f"{shards_dir}/val-{{000000..{len(val) - 1:06d}}}.tar", None)
    focal = view_focal_lengths(sizes, args.fov)

    def turned_by(degrees: float):
        """A decode that shows every clip from the car turned by ``degrees`` (+ = left)."""
        return lambda raw: rotate_clip(decode_clip(raw), math.radians(degrees), focal)

    base_pred, base_true = endpoints(model, data_cfg, decode_clip, args.seed)
    print(f"{len(base_pred)} lane-following frames outside junctions")
    print(f"{'turn (deg)':>10s} {'expert shift m':>15s} {'model shift m':>14s} {'response':>9s}")
    for degrees in args.offsets:
        pred, true = endpoints(model, data_cfg, turned_by(degrees), args.seed)
        expert_shift, model_shift = float(np.mean(true - base_true)), float(np.mean(pred - base_pred))
        print(f"{degrees:+10.1f} {expert_shift:+15.2f} {model_shift:+14.2f} {model_shift / expert_shift:9.2f}")

    if args.decompose is not None:
        decompose(model, data_cfg, focal, args.decompose, base_pred, base_true, args.seed)

    for degrees in args.yaw_history:
        def ramp(raw, delta=math.radians(degrees)):
            clip = dict(decode_clip(raw))
            yaw = np.asarray(clip["yaw"], dtype=np.float64)
            clip["yaw"] = yaw + delta * np.linspace(0.0, 1.0, len(yaw))
            return clip

        pred, _ = endpoints(model, data_cfg, ramp, args.seed)
        print(f"yaw history {degrees:+.1f} deg (sensors unchanged): mean endpoint y change "
              f"{float(np.mean(pred - base_pred)):+.3f} m")

    if args.probe is not None:
        turned = {d: stage_features(model, data_cfg, turned_by(d), args.seed) for d in (args.probe, -args.probe)}
        plain = stage_features(model, data_cfg, decode_clip, args.seed)
        print(f"{'stage':>16s} {'sensitivity':>12s} {'probe acc':>10s}   (turn ±{args.probe:g} deg)")
        for name in plain:
            sensitivity, accuracy = probe(plain[name], turned[args.probe][name], turned[-args.probe][name])
            print(f"{name:>16s} {sensitivity:12.3f} {accuracy:10.3f}")

    def blank(raw):  # every camera black: how much of the trajectory comes from the images at all
        clip = decode_clip(raw)
        return {k: (np.zeros_like(v) if k.startswith("rgb_") else v) for k, v in clip.items()}

    pred, _ = endpoints(model, data_cfg, blank, args.seed)
    print(f"cameras blanked: mean |endpoint y change| {float(np.mean(np.abs(pred - base_pred))):.3f} m")


if __name__ == "__main__":
    main()
