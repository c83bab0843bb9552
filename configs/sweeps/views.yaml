# Train once at 4 views, evaluate feed-forward at 2, 4 and 8 views (all variants share the training; only the
# evaluation dataset differs): mvhr sweep --config configs/sweeps/views.yaml
# Accuracy needs camera pairs; 1 view appears only in the runtime study (mvhr bench pipeline --views 1,...).
base: configs/sweeps/base.yaml
out: runs/sweeps/views
cache: runs/sweeps/cache   # shared by the sweeps: the same base trains once for all of them
threads: 2
seeds: [0, 1]
variants:
  views2:
    eval.synth.min_views: 2
    eval.synth.max_views: 2
  views4: {}
  views8:
    eval.synth.min_views: 8
    eval.synth.max_views: 8
