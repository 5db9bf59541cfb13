# Multi-GPU / multi-node data parallel. `devices` per node x `num_nodes` nodes.
defaults:
  - gpu
  - _self_
devices: ${oc.decode:${oc.env:LAD_DEVICES,8}}
num_nodes: ${oc.decode:${oc.env:LAD_NUM_NODES,1}}
strategy:
  _target_: lightning.pytorch.strategies.DDPStrategy
  # Stage 1 (λ_action = 0) leaves the action decoder without gradients in rows that do not feed p̂ to the decoder.
  find_unused_parameters: true
  static_graph: false
  # Buffers (anchors, frozen BatchNorm statistics) never change during training; broadcasting them at every
  # forward is a collective that hangs when ranks run different numbers of validation batches.
  broadcast_buffers: false
sync_batchnorm: false
