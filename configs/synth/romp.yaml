# The default dataset with ROMP-like pose maps: 32 pose channels that also carry each person's body pose as a
# single-view regressor sees it from that view (noise.pose_rad), the rest as configs/synth/default.yaml.
# mvhr synth --config configs/synth/romp.yaml --out data/synth_romp   (every key: mvhr config --schema synth)
synth:
  scenes: 200
  seed: 0
  min_persons: 1
  max_persons: 4
  min_views: 4
  max_views: 4
  width: 256
  height: 256
  min_occluders: 1
  max_occluders: 4
  stride: 8
  geo_channels: 16
  pose_channels: 32
  pose_maps: romp     # pose maps that carry the body pose, as ROMP's parameter maps (docs/synth.md)
  app_channels: 8
  semantic_strength: 0.3
  noise:
    preset: default
  threads: 2
