# Fig. Desensi_NoDecept_1: "the pursuer employs a desensitized strategy with Q = 1 for the case presented
# in Fig. DOC_colli" -> everything from DOC_colli, only Q changes (P_r, rho_2 uncertain).
# Caption times 0.4, 2.8, 5.7 s; the paper's outcome: capture. t_max = 5.7 + 2 = 7.7 s.
inherit: DOC_colli.yaml
scenario:
  Q: 1.0
  t_max: 7.7
