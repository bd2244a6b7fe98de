# The shipped `table` checkpoint's policy: the free-width policy of the table campaign (free
# widths, table views with the table's margin in the cloud) plus a new context encoder
# (paper eqs. 1-5), trained end to end on region-steering batches (paper §III-B) of which
# table_fraction show the object resting on the table, their targets the region's grasps
# above the table (training/data.py draw_batch).
# icgrasp train --config config/train_incontext_table.yaml --out campaigns/incontext-table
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
  context: true
max_context: 16             # 0..16 context grasps per scene, uniformly
steps: 2000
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
seed: 7
init_from: campaigns/table-free-width/table.pt  # the free-width policy
context_lr_scale: 10        # the new context encoder learns 10x faster than the pre-trained rest
table_views: 4              # resting poses per object, one camera view each
table_fraction: 0.6         # share of the scenes that show one
