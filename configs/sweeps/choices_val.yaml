# The method's stage-3 choices checked on the val split (never on test): each variant turns one choice back to
# its alternative, on the shared stages 1-2 of the base. mvhr sweep --config configs/sweeps/choices_val.yaml
base: configs/sweeps/base.yaml
out: runs/sweeps/choices_val
cache: runs/sweeps/cache   # shared by the sweeps: the same base trains once for all of them
threads: 2
seeds: [0]
overrides:                 # every run trains on train and is scored on the whole val split
  stage3.eval_split: val
  stage3.data.max_val_scenes: 0
variants:
  method: {}
  root_maps:
    stage3.smpl_head.root: maps
  root_regressed:
    stage3.smpl_head.root: regressed
  pelvis_centroid:
    stage3.smpl_head.pelvis: centroid
  no_sampled_maps:
    stage3.pooling.sampled_maps: false
  no_moments:
    stage3.pooling.moments: false
  unregistered:
    stage3.data.registration.enabled: false
