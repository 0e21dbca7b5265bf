# Expert data for distillation (issue 4): risk-conditioned RHC pursuer (Q and uncertainty model sampled per
# episode, 20% of them Q = 0, i.e. P_o) vs the RHC evader E_o, over the default scenario distribution.
#   learngame generate --config configs/generate.yaml [--set episodes=1024] [--out DIR] [--resume]
# For the deceptive evader E_d use configs/generate_deceptive.yaml. Cheap smoke test:
#   learngame generate --config configs/generate.yaml --set game.pursuer.strategy=pure_pursuit \
#       --set game.evader.strategy=flee --out /tmp/gen-smoke
episodes: 64          # small default; raise with --set episodes=N
batch_size: 32        # episodes stepped together = one chunk on disk
out: runs/generate-rhc
record_lookahead: true
progress: true
game:
  seed: 0
  device: cpu
  dtype: float64
  scenario:
    t_max: 12.0       # 120 decisions per episode at dt = 0.1
    event_mode: discrete
  pursuer:
    strategy: rhc
  evader:
    strategy: rhc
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
