"""Drivable area (``model.drivable_head``, lad_drive/models/drivable_head.py; not in the paper).

Contracts: the embedded world records the drivable area around the car as a 1 m grid in the ego frame
(``road_bev``, ROAD_BEV_*; the route ahead lies on it), the packer carries it, the yaw augmentation turns it with
the sensors; the head learns it from the frame's vision tokens (unknown cells carry no loss, the rest of the model
gets no gradient from it); at inference a mode with a waypoint on a cell the head calls off-road loses its score and
the trajectory is the best mode left — unless every mode leaves the road, when the scores stay as they were. Off by
default."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from test_model_support import one_torch_thread, random_batch, tiny_model  # noqa: F401

from lad_drive.constants import ROAD_BEV_CELLS, ROAD_BEV_LO
from lad_drive.data.yaw_rotation import move_grid

ON = ["model.drivable_head.enabled=true"]


def _road_ahead(frames, half_width_m: float = 2.0) -> torch.Tensor:
    """A straight road along x, |y| < half_width_m, on every frame."""
    y = ROAD_BEV_LO[1] + torch.arange(ROAD_BEV_CELLS) + 0.5
    row = (y.abs() < half_width_m).float()
    return row.expand(*frames, ROAD_BEV_CELLS, ROAD_BEV_CELLS).clone()


def test_off_by_default_and_its_loss_trains_only_the_head():
    assert tiny_model().drivable_head is None
    torch.manual_seed(3)
    tiny_model(ON, seed=3)
    after_with = torch.rand(1)
    tiny_model(seed=3)
    assert torch.equal(torch.rand(1), after_with), "the head's init draws nothing from the run's RNG stream"
    plain, with_head = tiny_model(seed=5).state_dict(), tiny_model(ON, seed=5).state_dict()
    assert all(torch.equal(plain[k], with_head[k]) for k in plain), "the planner starts as without the head"
    model = tiny_model(ON)
    features, targets = random_batch(model)
    targets["road_bev"] = _road_ahead(targets["end_flag"].shape)
    losses = model.training_loss(features, targets, lambda_action=1.0)
    assert losses["loss_drivable"] > 0 and torch.isfinite(losses["loss"])
    model.zero_grad()
    losses = model.training_loss(features, targets, lambda_action=1.0)
    (losses["loss"] - losses["loss_drivable"]).backward()
    grad = model.drivable_head.mlp[0].weight.grad
    assert grad is None or grad.abs().sum() == 0
    assert float(model.drivable_head.cells_seen) == 2 * float(targets["road_bev"][features["frame_mask"]].numel())
    targets["road_bev"][:] = float("nan")
    assert float(model.training_loss(features, targets, lambda_action=1.0)["loss_drivable"].detach()) == 0.0
    del targets["road_bev"]
    with pytest.raises(ValueError, match="road_bev"):
        model.training_loss(features, targets, lambda_action=1.0)
    from lad_drive.config import compose
    from lad_drive.errors import ConfigError
    from lad_drive.training.fit import check_drivable_head

    check_drivable_head(compose(["experiment=tiny"]))
    with pytest.raises(ConfigError, match="LMDrive"):
        check_drivable_head(compose(["experiment=tiny", "data=lmdrive"]))


def test_the_filter_drops_modes_that_leave_the_road_and_keeps_all_when_none_stays():
    head = tiny_model(ON).drivable_head
    tokens = torch.zeros(1, 1, 1)
    road = torch.full((1, ROAD_BEV_CELLS, ROAD_BEV_CELLS), -10.0)
    centre = int(-ROAD_BEV_LO[1])  # the column of y in [0, 1) m
    road[:, :, centre - 2: centre + 2] = 10.0  # logits: a 4 m road along x, y in [-2, 2)
    head.forward = lambda tokens, scan=None: road.expand(tokens.shape[0], -1, -1)
    x = torch.linspace(2.0, 20.0, 5)
    straight = torch.stack([x, torch.zeros(5)], -1)
    off = torch.stack([x, torch.linspace(1.0, 8.0, 5)], -1)  # drifts 8 m to the left
    far = torch.stack([x + 30.0, torch.zeros(5)], -1)  # beyond the grid: the head cannot tell, so it stays
    modes = torch.stack([off, straight, far])[None]
    assert head.on_road(tokens, modes).tolist() == [[False, True, True]]
    scores = torch.tensor([[0.7, 0.2, 0.1]])
    assert torch.equal(head.filter(tokens, modes, scores), scores), "a head that never saw a grid vetoes nothing"
    head.cells_seen.fill_(1.0)
    filtered = head.filter(tokens, modes, scores)
    assert torch.allclose(filtered, torch.tensor([[0.0, 2 / 3, 1 / 3]]))
    only_off = torch.stack([off, off + torch.tensor([0.0, 1.0])])[None]
    scores = torch.tensor([[0.7, 0.3]])
    assert torch.allclose(head.filter(tokens, only_off, scores), scores)


def test_predict_drives_the_best_mode_left_on_the_road():
    model = tiny_model(ON)
    features, _ = random_batch(model)
    plain = tiny_model(ON)
    plain.load_state_dict(model.state_dict())
    plain.drivable_head.filter_modes = False
    model.drivable_head.cells_seen.fill_(1.0)  # as after training on grids
    model.drivable_head.forward = lambda tokens, scan=None: torch.full((tokens.shape[0], ROAD_BEV_CELLS, ROAD_BEV_CELLS),
                                                           -10.0)  # nowhere is road ...
    generator = torch.Generator().manual_seed(0)
    ref = plain.predict(features, generator=generator)
    out = model.predict(features, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(out["trajectory"], ref["trajectory"])  # ... so every mode leaves it: nothing changes
    best = ref["mode_scores"].argmax(-1)
    model.drivable_head.on_road = lambda tokens, modes: torch.arange(modes.shape[1])[None].expand(
        modes.shape[0], -1) != best.flatten()[features["frame_mask"].flatten()][:, None]  # all but the best
    out = model.predict(features, generator=torch.Generator().manual_seed(0))
    valid = features["frame_mask"]
    assert (out["mode_scores"][valid].argmax(-1) != best[valid]).all()
    assert torch.allclose(out["mode_scores"][valid].sum(-1), torch.ones(int(valid.sum())))


def test_the_grid_turns_with_the_sensors():
    grid = np.zeros((1, ROAD_BEV_CELLS, ROAD_BEV_CELLS), np.float32)
    i, j = int(10 - ROAD_BEV_LO[0]), int(4 - ROAD_BEV_LO[1])  # the cell of (x, y) = (10.5, 4.5) m
    grid[0, i, j] = 1.0
    assert np.array_equal(move_grid(grid, 0.0), grid)
    turned = move_grid(grid, math.radians(20.0))  # seen from a car turned 20° left the point moves right
    x, y = 10.5 * math.cos(math.radians(20)) + 4.5 * math.sin(math.radians(20)), \
        -10.5 * math.sin(math.radians(20)) + 4.5 * math.cos(math.radians(20))
    assert turned[0, int(math.floor(x - ROAD_BEV_LO[0])), int(math.floor(y - ROAD_BEV_LO[1]))] == 1.0
    assert np.isnan(turned).any() and np.nansum(turned) >= 1.0  # corners turned in from outside are unknown


def test_the_world_records_the_drivable_area_the_route_runs_on(tmp_path):
    from lad_drive.eval.closed_loop import sim_config, suite_routes
    from lad_drive.sim import EmbeddedWorld

    world = EmbeddedWorld(sim_config(None))
    world.reset(suite_routes("tiny", 1001, sim_config(None), 1)[0])
    for _ in range(20):
        world.step(world.expert_control())
    grid = world.road_bev()
    assert grid.shape == (ROAD_BEV_CELLS, ROAD_BEV_CELLS) and grid.dtype == np.uint8
    car = grid[int(-ROAD_BEV_LO[0]), int(-ROAD_BEV_LO[1])]
    assert car == 1 and 0.05 < grid.mean() < 0.95  # the car is on the road, and the grid is not all road


def test_the_head_is_clipped_apart_so_the_planner_trains_as_without_it():
    """Global-norm clipping over every weight let the head's large BCE gradients shrink the planner's updates (a
    run with the head trained a different planner, docs/results.md §13): the system clips the head on its own."""
    from types import SimpleNamespace

    from lad_drive.training.system import LADDriveSystem

    model = tiny_model(ON)
    features, targets = random_batch(model)
    targets["road_bev"] = _road_ahead(targets["end_flag"].shape)
    model.training_loss(features, targets, lambda_action=1.0)["loss"].backward()
    head = {id(p) for p in model.drivable_head.parameters()}
    planner = [p for p in model.parameters() if p.grad is not None and id(p) not in head]
    copies = [torch.nn.Parameter(p.detach().clone()) for p in planner]
    for copy, p in zip(copies, planner):
        copy.grad = p.grad.clone()
    torch.nn.utils.clip_grad_norm_(copies, 0.3)  # what the planner's clipping does without a head
    expected = [copy.grad for copy in copies]
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad])
    LADDriveSystem.configure_gradient_clipping(SimpleNamespace(model=model), optimizer, 0.3, "norm")
    assert all(torch.equal(p.grad, e) for p, e in zip(planner, expected))
    head_grads = [p.grad for p in model.drivable_head.parameters() if p.grad is not None]
    assert float(torch.linalg.vector_norm(torch.stack([torch.linalg.vector_norm(g) for g in head_grads]))) <= 0.3 + 1e-6


def test_the_agent_can_switch_the_filter_and_its_threshold_per_run():
    from omegaconf import OmegaConf

    from lad_drive.agent.config import as_agent_config
    from lad_drive.agent.loading import build_agent
    from lad_drive.config import CONF_DIR
    from lad_drive.errors import ConfigError

    cameras = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "pack" / "embedded.yaml").cameras)
    run = {"data": {"pack": {"cameras": cameras}, "features": {"max_frames": 40}}}
    model = tiny_model(ON)
    cfg = as_agent_config({"inference": {"drivable_filter": False, "drivable_threshold": 0.3}})
    build_agent(model, cfg, run)
    assert model.drivable_head.filter_modes is False and model.drivable_head.threshold == 0.3
    with pytest.raises(ConfigError, match="drivable_head"):
        build_agent(tiny_model(), cfg, run)
