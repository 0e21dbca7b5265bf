# Fig. DOC_colli of the paper (Sec. 5.3, "Desensitization Against a Non-Deceptive Evader"):
#   eps = 0.3, r_o = 0.75, dt = 0.1, x_p0 = (0, 0), x_e0 = (3, 0), x_w0 = (2, 1.15),
#   u_c = 1, v_c = 0.6, rho_bar = [0, -0.25], rho = [0, -0.35]; rho_2 is the only uncertain parameter.
# Q = 0: the pursuer does not desensitize (he solves P_o) and, as in the paper, collides with the true obstacle.
# Q = 1 is Fig. Desensi_NoDecept_1 (desensitized pursuer):
#   learngame simulate --config configs/default.yaml --pursuer rhc --evader rhc --set scenario.Q=1
# The default strategies (pure pursuit vs flee along the line of sight) need no solver and run instantly;
# with them the pursuer also ends in the true obstacle (pursuer_collision at t = 1.6).
scenario:
  u_c: 1.0
  v_c: 0.6
  eps: 0.3
  r_o: 0.75
  dt: 0.1
  t_max: 20.0
  x_p0: [0.0, 0.0]
  x_e0: [3.0, 0.0]
  x_w0: [2.0, 1.15]
  rho_bar: [0.0, -0.25]
  rho: [0.0, -0.35]
  uncertainty: [rho_2]
  Q: 0.0
  relevance: logistic
  event_mode: discrete
pursuer:
  strategy: pure_pursuit
  settings: {}
evader:
  strategy: flee
  settings: {}
seed: 0
device: cpu
dtype: float64
