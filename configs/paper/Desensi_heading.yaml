# Fig. Desensi_heading: "parameters that are different from the case discussed in Fig.
# Desensi_NoDecept_1 are x_w0 = (4.5, 1), |rho| = 0.3; nominal heading 180 deg, true heading -150 deg";
# the heading psi_rho is the only uncertain parameter (polar sensitivities eq. Sg_speed/Sg_heading),
# the speed is certain. Q = 2.5 (caption). N = 10, dt = 0.1 as in Desensi_NoDecept_1.
# Caption times 1.2, 2.3, 10.0 s; the paper's outcome: capture. t_max = 10 + 2 = 12 s: the
# last snapshot is at t = 10.0 and the caption says the evader is captured (the same three times appear in the caption of Fig. Desensi_Decept_LM; possibly copied).
inherit: Desensi_NoDecept_1.yaml
scenario:
  x_w0: [4.5, 1.0]
  rho_bar: {speed: 0.3, heading_deg: 180.0}
  rho: {speed: 0.3, heading_deg: -150.0}
  uncertainty: [heading]
  Q: 2.5
  t_max: 12.0
