# A small base for trying a sweep quickly (the demo's 100-scene dataset and step counts):
#   mvhr sweep --config configs/sweeps/ablation.yaml --base configs/sweeps/demo_base.yaml --out runs/sweeps/ablation_demo
synth: configs/demo/synth.yaml
stages: [1, 2, 3]
stage1: configs/demo/stage1.yaml
stage2: configs/demo/stage2.yaml
stage3: configs/demo/stage3.yaml
