# Stage 3 on the large set with ROMP-like pose maps (docs/training.md, "ROMP-like pose maps"): as
# configs/stage3_large.yaml, on data/large_romp, from the stage-2 checkpoint of the default set made with
# configs/synth/romp.yaml, with 4 scenes per step (6000 steps, lr 3e-3), the body pose term (docs/training.md,
# "Supervising the body pose itself"), the root read from the regressor's orientation maps ("The root from the
# regressor's orientation maps") and stood upright on the ground plane ("Where the rest of CA comes from").
# Keys: mvhr config --schema stage3.
stage: 3
name: stage3_large_romp
init_from: runs/stage2_romp/checkpoint.ckpt
data:
  dir: data/large_romp
cluster:                # chosen on the val split (docs/training.md): fewer split persons, fewer missed ones
  link_radius: 0.12
  merge_radius: 0.1
  min_weight: 0.5       # with the 2D-mask instance maps: missed persons 0.51 -> 0.16 per scene, CA 137 -> 126 mm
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
  # the root relative to the orient.* maps' measurement (facing 37 -> 4 degrees), each measured root stood upright on
  # the ground plane of the non-human tokens (CA 129 -> 115 mm)
  root: maps_upright
loss:
  lambda_j2d: 1.0
  lambda_j3d: 1.0
  lambda_j3d_local: 1.0 # the body pose learns apart from the root's errors
  lambda_pose: 3.0      # body joint rotations vs the ground-truth body_pose: PA 73 -> 60 mm at 6000 steps
  lambda_root: 1.0
  lambda_seg: 0.0       # the silhouette term: 3.7 mm of CA for about 90 % of the step time (docs/training.md)
  seg_radius: 0.02
test_time:
  refine:
    enabled: false      # photometric camera refinement: made the cameras worse here (docs/training.md)
  person_fit:
    enabled: true         # each body fitted to the views' 2D detections at test time: CA 115 -> 93 mm without the pose correction (docs/training.md)
train:
  steps: 6000          # with the root from the maps, 12000 steps give the same (docs/training.md)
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
