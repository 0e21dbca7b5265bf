# Fig. Desensi_NoDecept_2: "parameters that are different from the previous case [Desensi_NoDecept_1]
# are N = 5, dt = 0.2, x_w0 = (4, 0.1), rho_bar = [-0.25 0], rho = [-0.35 0]; rho_1 is the only uncertain
# parameter". Q = 1 (caption). Caption times 1.0, 3.0, 5.6 s; the paper's outcome: capture.
# t_max = 5.6 + 2 = 7.6 s.
inherit: Desensi_NoDecept_1.yaml
scenario:
  dt: 0.2
  x_w0: [4.0, 0.1]
  rho_bar: [-0.25, 0.0]
  rho: [-0.35, 0.0]
  uncertainty: [rho_1]
  Q: 1.0
  t_max: 7.6
pursuer:
  settings:
    N: 5
evader:
  settings:
    N: 5
