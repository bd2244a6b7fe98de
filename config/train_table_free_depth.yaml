# The clearance leg (config/train_table_clearance.yaml) with each target grasp also backed off
# along its approach as far as it still holds (depth_target: free, training/free_targets.py
# free_depths): many of the flow's raw samples that fail went too deep, into the object or the
# table (docs/results/training_campaign.md). The same start, data, seed and steps.
# icgrasp train --config config/train_table_free_depth.yaml --out campaigns/table-free-depth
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
width_target: free          # of the retreated grasp
depth_target: free
checkpoint_every: 250
val_every: 500
val_scenes: 16
val_grasps: 8
val_table_scenes: 24
threads: 1
seed: 7                     # the context leg's: its data and validation scenes
init_from: campaigns/incontext-table/table.pt  # the shipped table
context_lr_scale: 1         # the context encoder is trained already
table_views: 4              # resting poses per object, one camera view each
table_fraction: 0.6         # share of the scenes that show one
table_clearance: 0.01       # m: grasps closer to the table than this are no targets
