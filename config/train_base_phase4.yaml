# Fourth phase of the base checkpoint: from phase 3, half of the scenes resting on the table as a
# robot camera sees them (training/table_views.py), the rest as before.
# icgrasp train --config config/train_base_phase4.yaml --out campaigns/base-phase4  (--resume continues it)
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
steps: 12000
scenes_per_batch: 8
grasps_per_scene: 16
lr: 0.0003
lr_min: 0.00002
partial_fraction: 0.5
checkpoint_every: 250
val_every: 2000
val_scenes: 16
val_grasps: 8
threads: 2
seed: 4
init_from: campaigns/base-phase3/last.pt
table_views: 4              # resting poses per object, one camera view each
table_fraction: 0.5         # share of the scenes that show one
