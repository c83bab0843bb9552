# Registering the backbone's views before fusion (data.registration: depth and colour consistency of the lifted
# pixels, no ground truth). The method registers in stage 3 (training and inference); this sweep compares it with
# no registration anywhere and with registration in every stage:
# mvhr sweep --config configs/sweeps/registration.yaml
base: configs/sweeps/base.yaml
out: runs/sweeps/registration
cache: runs/sweeps/cache   # shared by the sweeps: the same base trains once for all of them
threads: 2
seeds: [0, 1]
variants:
  unregistered:
    stage3.data.registration.enabled: false
  stage3_registered: {}    # the method
  all_registered:
    stage1.data.registration.enabled: true
    stage2.data.registration.enabled: true
