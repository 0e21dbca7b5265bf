# Shared settings of the shipped distillation runs (pursuer.yaml, evader_eo.yaml, evader_ed.yaml inherit it).
# The scenario distribution is the one of configs/distribution.yaml (around Fig. DOC_colli): random
# positions, obstacle velocity, deviation of the true rho, uncertainty model and Q per episode.
# Dataset sizes are small on purpose: the RHC experts cost ~1 s per batched decision on the shared 2 cores.
scenario:
  u_c: 1.0
  v_c: 0.6
  eps: 0.3
  r_o: 0.75
  dt: 0.1
  t_max: 20.0
  relevance: logistic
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
  min_separation: 0.1
bc_episodes: 48
rollout_batch: 48
val_fraction: 0.2
policy: {hidden: [128, 128], activation: tanh}
loss: cosine
batch_size: 256
lr: 0.003
lr_schedule: cosine
lr_min_factor: 0.05
epochs: 300
patience: 40
dagger:
  rounds: 2
  episodes: 24
  epochs: 150
  beta: {kind: exponential, start: 0.5, decay: 0.5}
  max_samples: 200000
eval:
  episodes: 24
  seed: 1000003
  every_round: false
seed: 0
device: cpu
dtype: float64
progress: true
