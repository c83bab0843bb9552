# configs/stage3_large_romp.yaml with the views registered before fusion (data.registration, at training and
# test time) and each person's pelvis taken from the simulated regressor's body-centre maps triangulated over the
# registered cameras (smpl_head.pelvis: maps). The set needs the centre maps:
#   build/mvhr synth --config configs/synth/large_romp.yaml --out data/large_romp_c synth.centre_maps=true
# (its other channels are those of data/large_romp). Test CA / GA / PA 62.0 / 52.3 / 49.1 mm with the person fit
# (96.3 / 68.6 / 49.1 feed-forward) against the triangulation's 76.2 / 71.6 / 69.0 of the same detections over the
# same cameras; AE 1.31 -> 0.54 deg, s-TE 0.052 -> 0.025 (docs/training.md, "Fitting the bodies to the views' 2D
# detections"). Registration costs about 0.8 s per scene at test time, the person fit about 3 ms; the run took 33
# min at two threads beside another job. Keys: mvhr config --schema stage3.
stage: 3
name: stage3_large_romp_registered
init_from: runs/stage2_romp/checkpoint.ckpt
data:
  dir: data/large_romp_c
  registration:
    enabled: true       # the views registered before lifting (docs/training.md, "Registering the views")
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
  pelvis: maps          # the pelvis about the centre triangulated from the centre.* maps: 101 -> 96 mm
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
    enabled: true         # each body fitted to the views' 2D detections at test time: CA 96 -> 62 mm without the pose correction (docs/training.md)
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
