# Fig. Desensi_NoDecept_3: "parameters that are different from the case discussed in Fig.
# Desensi_NoDecept_2 are x_w0 = (-1, 0.1), rho_bar = [1.3 0], rho = [1.4 0]; rho_1 is the only uncertain
# parameter" (so N = 5, dt = 0.2 are kept). Q = 1 (caption). Caption times 2.4, 3.2, 6.4 s; the paper's
# outcome: capture (after a detour to the RCS valley below the nominal obstacle). t_max = 6.4 + 2 = 8.4 s.
inherit: Desensi_NoDecept_2.yaml
scenario:
  x_w0: [-1.0, 0.1]
  rho_bar: [1.3, 0.0]
  rho: [1.4, 0.0]
  uncertainty: [rho_1]
  t_max: 8.4
