# The embedded default dataset: routes collected in the highway-env world, packed into clip shards.
name: embedded
source_dir: ${paths.data_dir}/embedded/routes        # LMDrive-layout route folders written by `lad-data synth`
shards_dir: ${paths.data_dir}/embedded/shards        # webdataset shards written by `lad-data pack`
anchors_path: ${paths.data_dir}/embedded/anchors/anchors.npz
train_urls: ${.shards_dir}/train-{000000..000003}.tar
val_urls: ${.shards_dir}/val-{000000..000001}.tar
batch_size: 4
num_workers: 0
max_frames: 40
