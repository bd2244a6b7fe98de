# The base checkpoint for a robot's camera: from phase 3 of the campaign, 60 % of the scenes
# resting on the table as a robot camera sees them (training/table_views.py) with the table under
# the object in the cloud (geometry/support.py, 3 cm around its footprint), the rest as before.
# icgrasp train --config config/train_base_table.yaml --out campaigns/base-table  (--resume continues it)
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
  support_margin: 0.03      # m of table around the object's footprint in the policy's input
steps: 12000
scenes_per_batch: 8
grasps_per_scene: 16
lr: 0.0003
lr_min: 0.00002
partial_fraction: 0.5
checkpoint_every: 250
val_every: 1000
val_scenes: 16
val_grasps: 8
val_table_scenes: 24
threads: 1
seed: 5
init_from: campaigns/base-phase3/last.pt
table_views: 4              # resting poses per object, one camera view each
table_fraction: 0.6         # share of the scenes that show one
