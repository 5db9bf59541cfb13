# The LMDrive / GraphPilot dataset packed with `lad-data pack $LAD_DATASET_ROOT ${paths.data_dir}/lmdrive/shards`.
name: lmdrive
source_dir: ${paths.dataset_root}
shards_dir: ${paths.data_dir}/lmdrive/shards
anchors_path: ${paths.data_dir}/lmdrive/anchors/anchors.npz
train_urls: ${.shards_dir}/train-{000000..000255}.tar
val_urls: ${.shards_dir}/val-{000000..000031}.tar
batch_size: 2          # per GPU; 8 GPUs -> global batch 16 (paper)
num_workers: 6
max_frames: 40
