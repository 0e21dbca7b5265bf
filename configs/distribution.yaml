# Random scenarios around Fig. DOC_colli's setting: speeds, radii, dt and the referee come from
# default.yaml; positions, obstacle velocity, uncertainty model and Q are sampled per episode.
#   learngame simulate --config configs/distribution.yaml --episodes 64 --seed 1 --json
inherit: default.yaml
distribution:
  x_p0: [[-0.5, -0.5], [0.5, 0.5]]      # pursuer start box [[lo_1, lo_2], [hi_1, hi_2]]
  x_e0: [[2.5, -1.0], [4.0, 1.0]]       # evader start box
  x_w0: [[1.5, -1.5], [3.0, 1.5]]       # obstacle start box
  rho_bar_speed: [0.1, 0.4]             # nominal obstacle speed range
  rho_bar_heading_deg: [-180.0, 180.0]  # nominal obstacle heading range (degrees)
  rho_dev: [0.0, 0.15]                  # |rho - rho_bar|, applied in a uniformly random direction
  uncertainty_models: [[rho_1, rho_2], [rho_1], [rho_2], [speed], [heading]]
  Q: [0.0, 2.0]                         # scalar risk weight range
  Q_zero_prob: 0.2                      # probability of Q = 0 (original game P_o)
  min_separation: 0.1                   # start margin to the obstacle and the capture radius
