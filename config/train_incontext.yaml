# The shipped `incontext` checkpoint: the base policy plus the context encoder (paper §III),
# trained end to end on region-steering batches (paper §III-B, training_data.draw_batch).
# icgrasp train --config config/train_incontext.yaml --out runs/incontext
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
  context: true
max_context: 16             # 0..16 context grasps per scene, uniformly
steps: 7000
scenes_per_batch: 8
grasps_per_scene: 16
lr: 0.0005
lr_min: 0.00003
partial_fraction: 0.5
checkpoint_every: 250
val_every: 2000
val_scenes: 16
val_grasps: 8
threads: 2
seed: 2
init_from: icgrasp_ros/checkpoints/base.pt
context_lr_scale: 10        # the new context encoder learns 10x faster than the pre-trained rest
