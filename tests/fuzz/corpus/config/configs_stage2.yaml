# Stage 2: reprojection sampling, cross-modal fusion and spatial contrastive learning of instance embeddings.
# Starts from the stage-1 checkpoint; mvhr train --config configs/stage2.yaml (keys: mvhr config --schema stage2)
stage: 2
name: stage2
init_from: runs/stage1/checkpoint.ckpt
data:
  dir: data/synth
sampling:
  epsilon: 0.1
  tau_h: 0.3            # chosen on the val split: fewer persons lost whose tokens all score below 0.5 (0.5: the
                        # schema's default; docs/training.md)
embed:
  dim: 16
loss:
  lambda_mask: 1.0
  lambda_iv: 1.0
  lambda_cv: 1.0
  lambda_3d: 1.0
  lambda_sem: 0.5
  temperature: 0.1
  pixels_per_view: 256
  ramp_steps: 100
cluster:
  similarity: 0.6
  link_radius: 0.12     # chosen on the val split with instance_maps.source: masks (docs/training.md)
  min_weight: 0.5
  merge_radius: 0.1
instance_maps:
  source: masks         # each view's 2D instance-mask regions take the cluster rendered over them
  depth_tolerance: 0.1
  render_scale: 0.25    # the clusters' weights rendered at a quarter of the image size: scores as 1 on val, 1/16 of the pixels
train:
  steps: 1500
  lr: 2.0e-3
  schedule: cosine
  warmup_steps: 20
  seed: 0
  threads: 2
  checkpoint_every: 500
  log_every: 25
  out_dir: runs
eval_split: test
