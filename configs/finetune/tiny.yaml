# Tiny fine-tuning run used by tests/training/test_finetune.py: seconds on one core. Give the start checkpoint with
#   --set pursuer.strategy=checkpoint:PATH   (any pursuer policy; the evader flees: an expert, constant actions)
name: finetune-tiny
rounds: [pursuer]
pursuer: {strategy: "checkpoint:checkpoints/pursuer_risk_dagger.pt"}
evader: {strategy: flee}
scenario:
  u_c: 1.0
  v_c: 0.6
  eps: 0.3
  r_o: 0.75
  dt: 0.1
  t_max: 6.0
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
iterations: 20
episodes: 16
window: 10
optim: {lr: 0.003, schedule: constant}
eval: {episodes: 12, seed: 99, every: 10}
acceptance: {opponent: flee, expert: pure_pursuit, Q: [0.0, 1.0], episodes: 12, seed: 5}
progress: false
plots: false
seed: 0
