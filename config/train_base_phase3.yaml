# Third phase of the base checkpoint: continues from the shipped base at a lower rate.
# icgrasp train --config config/train_base_phase3.yaml --out campaigns/base-phase3  (--resume continues it)
dataset: data/grasps
objects: id                 # procedural + random_urdfs 0000-0799
val_objects: rand/0000-0799
policy:
  channels: 16
  l_max: 2
  num_points: 512
  level_sizes: [128, 32]
  k_query: 12
  k_query_coarse: 4
  query_layers: 1
steps: 16000
scenes_per_batch: 8
grasps_per_scene: 16
lr: 0.0005
lr_min: 0.00002
partial_fraction: 0.5
checkpoint_every: 250
val_every: 2000
val_scenes: 16
val_grasps: 8
threads: 1
seed: 3
init_from: icgrasp_ros/checkpoints/base.pt
