# The demo's stage 3: the method of configs/stage3.yaml (SMPL regression on the frozen stage-2 model, the views
# registered before lifting, the person fit at test time) with fewer steps, evaluated on the test split through
# the inference path, beside the triangulation baseline and the constant mean pose.
stage: 3
name: demo_stage3
init_from: runs/demo_stage2/checkpoint.ckpt
data:
  dir: data/demo
  registration:
    enabled: true
cluster:
  link_radius: 0.12
  merge_radius: 0.1
  min_weight: 0.5
pooling:
  hidden: [64]
  token_dim: 64
  position_scale: 5.0
  sampled_maps: true
  moments: true
smpl_head:
  hidden: [128, 128]
  root: maps_upright
  pelvis: maps
loss:
  lambda_j2d: 1.0
  lambda_j3d: 1.0
  lambda_j3d_local: 1.0
  lambda_pose: 3.0
  lambda_root: 1.0
  lambda_seg: 0.0
test_time:
  person_fit:
    pose_prior_deg: 7   # the fit corrects the joints' rotations too (configs/stage3.yaml)
train:
  steps: 2000
  batch_size: 4
  lr: 3.0e-3
  schedule: cosine
  warmup_steps: 50
  seed: 0
  threads: 2
  checkpoint_every: 500
  log_every: 50
  out_dir: runs
eval_split: test
