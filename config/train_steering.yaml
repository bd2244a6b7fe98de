# The shipped learned context steering (icgrasp_ros/checkpoints/steering.pt): a comparison of
# frozen ϕ features (model/context_scorer.py) trained on region episodes (training/steering.py)
# on the `incontext` checkpoint's ϕ.
# icgrasp train-steering --checkpoint incontext --out icgrasp_ros/checkpoints/steering.pt
dataset: data/grasps
objects: id                 # procedural + random_urdfs 0000-0799 ...
exclude: rand/0700-0799     # ... minus the held-out policy-ID objects
max_objects: 480            # a seeded choice of the training objects with dataset grasps
held_out: [rand/0700-0799, rand/0800-0899]
held_out_objects: 24        # per held-out set
grasps: 128                 # verified grasps per object in the feature bank
regions: 32                 # random target regions per object
steps: 3000
episodes: 32                # episodes per step
queries: 128                # query grasps per episode
flow_queries: 0             # flow samples per object as the queries (0: other verified grasps)
outcomes: null              # an outcome bank whose executed samples are the queries (in region and held)
outcome_scenes: 0           # or collect one: training scenes per kind (0: none) ...
outcome_kinds: [full, partial]  # ... of these kinds
outcome_grasps: 64          # ... with this many executed flow samples each
max_context: 16             # K ~ U{1..16} context grasps per episode
hidden: 256
embed: 64
lr: 0.002
weight_decay: 0.00001
seed: 0
