# The demo's stage 3: SMPL regression on the frozen stage-2 model (runs/demo_stage2), evaluated on the test split
# through the inference path, with the triangulation baseline.
stage: 3
name: demo_stage3
init_from: runs/demo_stage2/checkpoint.ckpt
data:
  dir: data/demo
train:
  steps: 600
  lr: 2.0e-3
  schedule: cosine
  warmup_steps: 20
  seed: 0
  threads: 2
  checkpoint_every: 500
  log_every: 50
  out_dir: runs
eval_split: test
