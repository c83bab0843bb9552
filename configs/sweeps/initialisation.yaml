# Robustness to the backbone's quality (the paper's VGGT-vs-AnySplat table):
#   mvhr sweep --config configs/sweeps/initialisation.yaml
base: configs/sweeps/base.yaml
out: runs/sweeps/initialisation
cache: runs/sweeps/cache   # shared by the sweeps: the same base trains once for all of them
threads: 2
seeds: [0, 1]
variants:
  default: {}
  # larger camera and depth errors of the simulated backbone
  hard:
    synth.noise.preset: hard
  # a weaker feature simulator: less class signal in the geometry maps, twice the feature noise, and joint
  # heatmaps instead of the ROMP-like body-pose maps
  weak_features:
    synth.semantic_strength: 0.1
    synth.noise.feature_noise: 0.2
    synth.pose_maps: heatmaps
