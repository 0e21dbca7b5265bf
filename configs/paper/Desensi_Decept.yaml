# Fig. Desensi_Decept: the common deceptive-evader parameters (Decept_colli), the pursuer desensitizes
# with Q = 0.5 over both rho_1 and rho_2 ("both rho_1 and rho_2 are the uncertain parameters").
# Caption times 1.3, 3.8, 8.4 s; the paper's outcome: capture. t_max = 8.4 + 2 = 10.4 s.
inherit: Decept_colli.yaml
scenario:
  uncertainty: [rho_1, rho_2]
  Q: 0.5
  t_max: 10.4
