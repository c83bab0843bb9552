# configs/synth/large.yaml with ROMP-like pose maps (as configs/synth/romp.yaml) and the regressor's root orientation
# maps: 2000 scenes for stage 3.
# mvhr synth --config configs/synth/large_romp.yaml --out data/large_romp   (every key: mvhr config --schema synth)
synth:
  scenes: 2000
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
  orient_maps: true   # and each person's root orientation in the view's camera frame (orient.000..005)
  app_channels: 8
  semantic_strength: 0.3
  noise:
    preset: default
  threads: 2
