# Second phase of the shipped `base` checkpoint: continues from the first (config/train_base.yaml).
# icgrasp train --config config/train_base_phase2.yaml --out runs/base2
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
steps: 10000
scenes_per_batch: 8
grasps_per_scene: 16
lr: 0.001
lr_min: 0.00003
partial_fraction: 0.5
checkpoint_every: 250
val_every: 1000
val_scenes: 16
val_grasps: 8
threads: 2
seed: 1
init_from: runs/base/last.pt
