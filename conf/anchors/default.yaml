# `lad-data anchors`: k-means over the expert 5-waypoint futures (ego frame) -> anchors + normalisation box.
k: 20                         # number of anchors (paper: 20)
seed: 0                       # k-means initialisation and trajectory subsampling
n_init: 10                    # k-means restarts
max_trajectories: 200000      # seeded subsample above this many futures
split: train                  # shards of this split only (manifest); null = every shard given
robust_quantiles: [0.005, 0.995]  # robust range of the GT futures that the box must contain
margin_m: 1.0                 # added on every side of the box
plot_background: 2000         # GT futures drawn behind the anchors in anchors.png
