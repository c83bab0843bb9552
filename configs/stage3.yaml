# Stage 3: person-token pooling and SMPL regression on the frozen stage-2 model; evaluation through mvhr infer.
# mvhr train --config configs/stage3.yaml (keys: mvhr config --schema stage3). The model sections (fusion, head,
# sampling, cross_modal, embed, projection) must be those of the stage-2 run in init_from.
stage: 3
name: stage3
init_from: runs/stage2/checkpoint.ckpt
data:
  dir: data/synth
pooling:
  hidden: [64]
  token_dim: 64
  gamma: 1.0
  s_min: 1.0
smpl_head:
  hidden: [128, 128]
loss:
  lambda_j2d: 1.0
  lambda_j3d: 1.0
  lambda_seg: 0.1
  seg_radius: 0.02
test_time:
  refine:
    enabled: false      # photometric camera refinement: made the cameras worse here (docs/training.md)
train:
  steps: 3000
  lr: 2.0e-3
  schedule: cosine
  warmup_steps: 50
  seed: 0
  threads: 2
  checkpoint_every: 500
  log_every: 25
  out_dir: runs
eval_split: test
