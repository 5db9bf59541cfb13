"""What the action decoder and the diffusion decoder learn from each other (``model.loss``, ``model.action_decoder``).

* p̂ conditions the decoder with its gradient: the trajectory loss reaches the action head through it, as in the
  released code (a detached p̂ learnt the direction worse, results §2);
* ``belief_teacher_forcing`` conditions the decoder on the one-hot label for a share of the frames, so it learns
  what each intent means even while p̂ is still uninformative;
* a row without "Lat. Act." (Table 3 diffusion / ego) never trains the action CE.
"""

from __future__ import annotations

import torch

from tests.test_model_support import one_torch_thread, random_batch, tiny_model  # noqa: F401


def _action_head_grad(model, features, targets) -> float:
    model.zero_grad()
    model.training_loss(features, targets, lambda_action=0.0)["loss"].backward()
    return sum(float(p.grad.abs().sum()) for p in model.action_decoder.parameters() if p.grad is not None)


def test_the_trajectory_loss_reaches_the_action_head_through_the_belief():
    model = tiny_model()
    features, targets = random_batch(model)
    assert _action_head_grad(model, features, targets) > 0  # released behaviour: L_wp trains p̂ even at λ_action = 0


def test_teacher_forcing_conditions_the_decoder_on_the_label():
    model = tiny_model(["model.loss.belief_teacher_forcing=1.0"])
    features, targets = random_batch(model)
    readout, _, _ = model.rows(features)
    actions = model.action_decoder(readout)
    labels = targets["lateral_action"][features["frame_mask"]]
    labels[0] = -1  # an unknown label keeps p̂
    belief = model._training_belief(actions, labels)
    expected = torch.nn.functional.one_hot(labels[1:], 6).float()
    torch.testing.assert_close(belief[1:], expected)
    torch.testing.assert_close(belief[0], actions["lateral_logits"][0].softmax(-1))
    none = tiny_model()._training_belief(actions, labels)
    torch.testing.assert_close(none, actions["lateral_logits"].float().softmax(-1))


def test_rows_without_lateral_action_never_train_the_action_head():
    for overrides in (["model.diffusion.state_intent.use_lateral=false"],
                      ["model.diffusion.state_intent.use_lateral=false", "model.diffusion.state_intent.use_ego=false"]):
        model = tiny_model(overrides)
        assert not model.supervises_action_head
        features, targets = random_batch(model)
        out = model.training_loss(features, targets, lambda_action=1.0)
        assert float(out["loss_action"].detach()) == 0.0
        assert _action_head_grad(model, features, targets) == 0
    assert tiny_model().supervises_action_head
    assert tiny_model(["model.diffusion.state_intent.use_lateral=false", "model.action_decoder.supervised=true"]
                      ).supervises_action_head


def test_the_papers_sum_over_anchors_is_k_times_the_released_mean():
    model = tiny_model()
    features, targets = random_batch(model)
    torch.manual_seed(0)
    base = model.training_loss(features, targets, 1.0)
    summed = tiny_model(["model.loss.cls_reduction=sum_anchors"])
    summed.load_state_dict(model.state_dict())
    torch.manual_seed(0)
    k = model.anchors.shape[0]
    torch.testing.assert_close(summed.training_loss(features, targets, 1.0)["loss_cls"], base["loss_cls"] * k)
