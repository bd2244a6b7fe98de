# The former table checkpoint's policy trained on for 3000 steps with the grasps' width as the
# widest opening the fingers sweep without collision (width_target: free,
# training/free_targets.py free_widths); config/train_table_contact_width.yaml is its control
# (docs/results/training_campaign.md).
# icgrasp train --config config/train_table_free_width.yaml --out campaigns/table-free-width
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
steps: 3000
scenes_per_batch: 8
grasps_per_scene: 16
lr: 0.0001
lr_min: 0.00001
partial_fraction: 0.5
target: posterior
width_target: free
checkpoint_every: 250
val_every: 500
val_scenes: 16
val_grasps: 8
val_table_scenes: 24
threads: 1
seed: 6
init_from: campaigns/base-table-2-posterior/table.pt  # the former table checkpoint
table_views: 4              # resting poses per object, one camera view each
table_fraction: 0.6         # share of the scenes that show one
