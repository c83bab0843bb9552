# Stage 3: person-token pooling and SMPL regression on the frozen stage-2 model, then its evaluation through the
# inference path: mvhr train --config configs/stage3.yaml (keys: mvhr config --schema stage3 --comments).
# The method as measured best (docs/training.md, "Stage 3"); alternatives and their measured effect are named
# beside each choice. The model sections of stages 1 and 2 come from init_from's checkpoint.
stage: 3
name: stage3
init_from: runs/stage2/checkpoint.ckpt
data:
  dir: data/synth
  registration:
    enabled: true       # test-time step: the views registered before lifting (training and inference); off: the
                        # backbone's cameras as given (the feed-forward rows are always reported without it)
cluster:                # chosen on the val split: fewer split persons, fewer missed ones
  link_radius: 0.12
  merge_radius: 0.1
  min_weight: 0.5
pooling:
  hidden: [64]
  token_dim: 64
  gamma: 1.0
  s_min: 1.0
  position_scale: 5.0   # p − c in about metres at the default camera distances
  sampled_maps: true    # the pose / appearance / geometry samples themselves, not only what stage 2 kept of them
  moments: true         # feature ⊗ offset: where each feature lies on the body (facing, left and right)
smpl_head:
  hidden: [128, 128]
  root: maps_upright    # the root relative to the orient.* maps' measurement, stood upright on the ground plane of
                        # the non-human tokens (alternatives: maps, regressed)
  pelvis: maps          # the pelvis about the centre triangulated from the centre.* maps (alternative: centroid)
loss:
  lambda_j2d: 1.0
  lambda_j3d: 1.0
  lambda_j3d_local: 1.0 # the body pose learns apart from the root's errors
  lambda_pose: 3.0      # body joint rotations against the ground-truth body_pose
  lambda_root: 1.0
  lambda_seg: 0.0       # the silhouette term: a few mm of CA for most of the step time (docs/training.md)
  seg_radius: 0.02
test_time:
  refine:
    enabled: false      # photometric camera refinement: made the cameras worse here (docs/training.md)
  person_fit:
    enabled: true       # test-time step: each body fitted to the views' 2D detections
    pose_prior_deg: 7   # ... its joints' rotations too, within about 7 deg each (0: only where it is, its turn and size)
    cameras: false      # alternative: the views' cameras refined with the fitted bodies (val AE 0.51 -> 0.56 deg here;
                        # 2.79 -> 2.26 deg with the hard backbone's cameras; docs/training.md)
train:
  steps: 6000
  batch_size: 4
  lr: 3.0e-3
  schedule: cosine
  warmup_steps: 50
  seed: 0
  threads: 2
  checkpoint_every: 1000
  log_every: 25
  out_dir: runs
eval_split: test
