# The base of the paper's sweeps: the default synthetic dataset and the three stages' default configs.
# A sweep file (ablation.yaml, ...) names it as `base:`; its variants override keys of it (synth.*, stageK.*).
# The sweep sets data.dir, init_from, train.seed, train.threads, train.out_dir and name itself.
synth: configs/synth/default.yaml
stages: [1, 2, 3]
stage1: configs/stage1.yaml
stage2: configs/stage2.yaml
stage3: configs/stage3.yaml
