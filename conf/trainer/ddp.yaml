# Multi-GPU / multi-node data parallel. `devices` per node x `num_nodes` nodes.
defaults:
  - gpu
  - _self_
devices: ${oc.decode:${oc.env:LAD_DEVICES,8}}
num_nodes: ${oc.decode:${oc.env:LAD_NUM_NODES,1}}
strategy:
  _target_: lightning.pytorch.strategies.DDPStrategy
  find_unused_parameters: false
  static_graph: false
sync_batchnorm: false
use_distributed_sampler: false   # webdataset splits shards by node/worker itself
