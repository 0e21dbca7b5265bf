# Tiny, solver-free distillation used by tests/training/test_distill.py: the "expert" is pure pursuit against a
# fleeing evader, so a run takes seconds. It exercises BC, DAgger, the run directory and the evaluation.
#   learngame distill --config configs/distill/tiny.yaml --out runs/distill-tiny
name: distill-tiny
player: pursuer
expert: {strategy: pure_pursuit}
opponent: {strategy: flee}
scenario:
  u_c: 1.0
  v_c: 0.6
  eps: 0.3
  r_o: 0.75
  dt: 0.1
  t_max: 10.0
  event_mode: discrete
distribution:
  x_p0: [[-0.5, -0.5], [0.5, 0.5]]
  x_e0: [[2.5, -1.0], [4.0, 1.0]]
  x_w0: [[1.5, -1.5], [3.0, 1.5]]
  rho_bar_speed: [0.1, 0.4]
  rho_bar_heading_deg: [-180.0, 180.0]
  rho_dev: [0.0, 0.15]
  uncertainty_models: [[rho_1, rho_2], [rho_1], [rho_2], [speed], [heading]]
  Q: [0.0, 2.0]
  Q_zero_prob: 0.2
bc_episodes: 24
rollout_batch: 24
val_fraction: 0.25
policy: {hidden: [32, 32], activation: tanh}
loss: cosine
batch_size: 128
lr: 0.01
lr_schedule: cosine
epochs: 8
patience: 4
dagger:
  rounds: 2
  episodes: 12
  epochs: 4
  beta: {kind: exponential, start: 0.5, decay: 0.5}
  max_samples: 4000
eval:
  episodes: 24
  seed: 777
seed: 0
dtype: float64
