# Settings of the large distillation runs from a `learngame generate` dataset (pursuer_large.yaml,
# evader_eo_large.yaml inherit it): thousands of expert episodes at t_max = 12 s (configs/generate.yaml),
# a wider network on line-of-sight features (rotation-equivariant policy), one DAgger round.
#   learngame generate --config configs/generate.yaml --set episodes=4096 --set batch_size=512 --out DATA
#   learngame distill --config configs/distill/pursuer_large.yaml --set dataset=DATA --out RUN
inherit: base.yaml
scenario:
  t_max: 12.0          # as configs/generate.yaml
policy: {hidden: [256, 256, 256], activation: silu, features: los}
augment_mirror: true  # reflected copies of the training samples (a symmetry of the game)
batch_size: 1024
lr: 0.002
epochs: 40
patience: 10
rollout_batch: 128
dagger:
  rounds: 1
  episodes: 128
  epochs: 20
  beta: {kind: exponential, start: 0.5, decay: 0.5}
  max_samples: 1000000
eval:
  episodes: 64
  every_round: true
progress: true
