# Registering the backbone's views before fusion (data.registration: depth and colour consistency of the lifted
# pixels, no ground truth) in every stage, against the same chain without it:
# mvhr sweep --config configs/sweeps/registration.yaml
base: configs/sweeps/base.yaml
out: runs/sweeps/registration
cache: runs/sweeps/cache   # shared by the sweeps: the same base trains once for all of them
threads: 2
seeds: [0]
variants:
  unregistered: {}
  registered:
    stage1.data.registration.enabled: true
    stage2.data.registration.enabled: true
    stage3.data.registration.enabled: true
