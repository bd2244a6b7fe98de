# Width study, 32 channels per l: the table campaign's data and target trained from scratch on
# one CPU core, beside the other width on the other core, so the two validation curves compare
# model width at equal steps and at equal compute (docs/results/training_campaign.md).
# icgrasp train --config config/train_width_32.yaml --out campaigns/width-32  (--resume continues it)
dataset: data/grasps
objects: id                 # procedural + random_urdfs 0000-0799
val_objects: rand/0000-0799
policy:
  channels: 32
  l_max: 2
  num_points: 512
  level_sizes: [128, 32]
  k_query: 12
  k_query_coarse: 4
  query_layers: 1
  support_margin: 0.03      # m of table around the object's footprint in the policy's input
steps: 5000                 # about 100 minutes of one core at this width, beside other work
scenes_per_batch: 8
grasps_per_scene: 16
lr: 0.002
lr_min: 0.0001
partial_fraction: 0.5
target: posterior
checkpoint_every: 250
val_every: 1000
val_scenes: 16
val_grasps: 8
val_table_scenes: 24
threads: 1
seed: 5                     # the table campaign's validation scenes
table_views: 4              # resting poses per object, one camera view each
table_fraction: 0.6         # share of the scenes that show one
