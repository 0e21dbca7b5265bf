# Fig. Decept_colli (Sec. 5.5): P_o (Q = 0) against a purely deceptive evader E_d (alpha_o = 0,
# alpha_d = 1, pure-pursuit model of the pursuer), pursuer collides with the true obstacle.
# Text, common to Figs. Decept_colli - Desensi_Decept_LM: N = 10, dt = 0.1, x_p0 = (0,0), x_e0 = (4,0),
# x_w0 = (3,1.65), u_c = 1, v_c = 0.6, rho_bar = [0 -0.25], rho = [0 -0.35].
# Not restated there, taken from DOC_colli (inherited): eps = 0.3, r_o = 0.75. The uncertainty set does
# not matter for Q = 0; rho_2 kept from DOC_colli. Caption times 0.6, 1.7, 2.6 s; t_max = 2.6 + 2 = 4.6 s.
inherit: DOC_colli.yaml
scenario:
  x_e0: [4.0, 0.0]
  x_w0: [3.0, 1.65]
  rho_bar: [0.0, -0.25]
  rho: [0.0, -0.35]
  Q: 0.0
  t_max: 4.6
evader:
  strategy: deceptive   # E_d
  settings:
    N: 10
    alpha_o: 0.0
    alpha_d: 1.0
