# The context encoder (paper eqs. 1-5) trained further on the posterior-mean target
# (model/posterior_target.py): in a region-steering batch the target is the mean displacement
# over the region's grasps given x_t, so what the context tells (which region) is the whole
# signal rather than a small part of a noisy one. From the shipped `incontext`.
# icgrasp train --config config/train_incontext_posterior.yaml --out campaigns/incontext-posterior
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
target: posterior
steps: 4000
scenes_per_batch: 8
grasps_per_scene: 16
lr: 0.0003
lr_min: 0.00002
partial_fraction: 0.5
checkpoint_every: 250
val_every: 1000
val_scenes: 16
val_grasps: 8
threads: 1
seed: 3
init_from: icgrasp_ros/checkpoints/incontext.pt
context_lr_scale: 10        # the context encoder learns 10x faster than the pre-trained rest
