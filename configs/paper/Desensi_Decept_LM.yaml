# Fig. Desensi_Decept_LM: desensitized pursuer (Q = 0.5, caption) against the deceptive evader, uncertainty
# in rho_2 only; the paper's outcome: the pursuer is stuck in a local minimum (no capture, no collision).
# AMBIGUITY: the text lists parameters "common for the results shown in Figs. Decept_colli -
# Desensi_Decept_LM" (x_e0 = (4,0), x_w0 = (3,1.65), ...) and later says "simulation parameters for Figs.
# Desensi_NoDecept_1 and Desensi_Decept_LM are the same" (x_e0 = (3,0), x_w0 = (2,1.15), Q = 1).
# Our choice: the explicit common list (inherit Desensi_Decept, only the uncertainty set changes to
# rho_2, Q = 0.5 from the caption); we read the second sentence as "same uncertainty set (rho_2 only) as
# Desensi_NoDecept_1". The other reading is run as a variant in docs/paper_reproduction.md.
# Caption times 1.2, 2.3, 10.0 s: t_max = 10 s, so "stuck" = the game reaches t_max = 10 s with neither
# capture nor a collision.
inherit: Desensi_Decept.yaml
scenario:
  t_max: 10.0
  uncertainty: [rho_2]
  Q: 0.5
