# The demo's stage 2: instance embeddings from the demo's stage-1 checkpoint (runs/demo), association on the test split.
stage: 2
name: demo_stage2
init_from: runs/demo/checkpoint.ckpt
data:
  dir: data/demo
  max_val_scenes: 8
sampling:
  tau_h: 0.3            # as configs/stage2.yaml
loss:
  pixels_per_view: 256
  ramp_steps: 100
cluster:                # as configs/stage2.yaml
  similarity: 0.6
  link_radius: 0.12
  min_weight: 0.5
  merge_radius: 0.1
instance_maps:
  source: masks
  depth_tolerance: 0.1
  render_scale: 0.25    # the clusters' weights rendered at a quarter of the image size: scores as 1 on val, 1/16 of the pixels
train:
  steps: 800
  lr: 2.0e-3
  schedule: cosine
  warmup_steps: 20
  seed: 0
  threads: 2
  checkpoint_every: 500
  log_every: 100
  out_dir: runs
eval_split: test
