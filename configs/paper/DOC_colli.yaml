# Fig. DOC_colli (Sec. 5.3): the pursuer does not desensitize (Q = 0, game P_o) against a non-deceptive
# RHC evader (E_o) and collides with the true obstacle.
# Text: eps = 0.3, r_o = 0.75, N = 10, dt = 0.1, x_p0 = (0,0), x_e0 = (3,0), x_w0 = (2,1.15),
# u_c = 1, v_c = 0.6, rho_bar = [0 -0.25], rho = [0 -0.35], rho_2 the only uncertain parameter.
# Not in the text (our choices): t_max = the figure's last caption time + 2 s in every case (a capture or
# collision the paper shows by its last panel must come before; Desensi_Decept_LM: exactly its last panel);
# this figure has no time stamps, so 10 s (the collision happens long before); relevance = logistic (the paper's gamma); discrete referee (the paper imposes the constraints
# and evaluates the game at the sample instants).
scenario:
  u_c: 1.0
  v_c: 0.6
  eps: 0.3
  r_o: 0.75
  dt: 0.1
  t_max: 10.0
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
  strategy: rhc        # Algorithm 1 Pursuer_Game; Q = 0 makes it P_o
  settings:
    N: 10
evader:
  strategy: rhc        # Algorithm 1 Evader_Game (E_o)
  settings:
    N: 10
seed: 0
device: cpu
dtype: float64
