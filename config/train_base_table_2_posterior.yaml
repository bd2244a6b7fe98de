# The second leg of the table campaign (config/train_base_table_2.yaml) with the posterior-mean
# flow target (model/posterior_target.py): the same start, data, seed and steps, so the two legs'
# validation curves compare the targets at equal compute (docs/results/training_campaign.md).
# icgrasp train --config config/train_base_table_2_posterior.yaml --out campaigns/base-table-2-posterior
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
steps: 8000
scenes_per_batch: 8
grasps_per_scene: 16
lr: 0.0001
lr_min: 0.00001
partial_fraction: 0.5
target: posterior
checkpoint_every: 250
val_every: 1000
val_scenes: 16
val_grasps: 8
val_table_scenes: 24
threads: 1
seed: 5                     # as the first leg: the same validation scenes
init_from: campaigns/base-table/last.pt
table_views: 4              # resting poses per object, one camera view each
table_fraction: 0.6         # share of the scenes that show one
