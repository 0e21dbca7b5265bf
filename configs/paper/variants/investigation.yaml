# The investigation variants behind docs/paper_reproduction.md ("Variants"): each replays one paper case with
# config overrides and/or the pursuer's sensitivity time counted from the current decision.
#   learngame reproduce-paper --variants all --out runs/paper-variants --doc docs/paper_reproduction.md --no-figures
# Schema: learngame.paper.variants.Variant (label, case, overrides, relative_time, question).
variants:
  - {label: nd1_long, case: Desensi_NoDecept_1, overrides: ["scenario.t_max=20"], question: "captures later?"}
  - {label: nd1_Q0.1, case: Desensi_NoDecept_1, overrides: ["scenario.Q=0.1"], question: "weaker risk"}
  - {label: nd1_Q0.3, case: Desensi_NoDecept_1, overrides: ["scenario.Q=0.3", "scenario.t_max=15"], question: "weaker risk"}
  - {label: nd1_rel, case: Desensi_NoDecept_1, overrides: ["scenario.t_max=15"], relative_time: true,
     question: "sensitivity time from the decision"}
  - {label: nd1_N20, case: Desensi_NoDecept_1, overrides: ["pursuer.settings.N=20", "evader.settings.N=20"],
     question: "longer horizon"}
  - {label: nd2_long, case: Desensi_NoDecept_2, overrides: ["scenario.t_max=20"], question: "captures later?"}
  - {label: nd2_rel, case: Desensi_NoDecept_2, relative_time: true, question: "sensitivity time from the decision"}
  - {label: nd3_rel, case: Desensi_NoDecept_3, relative_time: true, question: "sensitivity time from the decision"}
  - {label: nd3_N10, case: Desensi_NoDecept_3, overrides: ["pursuer.settings.N=10", "evader.settings.N=10"],
     question: "longer horizon"}
  - {label: nd3_Q10, case: Desensi_NoDecept_3, overrides: ["scenario.Q=10"], question: "stronger risk"}
  - {label: nd3_truth, case: Desensi_NoDecept_3, overrides: ["scenario.rho_bar=[1.4,0]"], question: "pursuer told the true rho"}
  - {label: nd3_truth_Q0, case: Desensi_NoDecept_3, overrides: ["scenario.rho_bar=[1.4,0]", "scenario.Q=0"],
     question: "true rho, no risk"}
  - {label: dd_margin, case: Desensi_Decept, overrides: ["evader.settings.margin=0.000001", "scenario.t_max=20"],
     question: "evader keeps 1e-6 clearance"}
  - {label: dd_N20, case: Desensi_Decept, overrides: ["pursuer.settings.N=20"], question: "longer pursuer horizon"}
  - {label: dd_margin_rel, case: Desensi_Decept, overrides: ["evader.settings.margin=0.000001", "scenario.t_max=20"],
     relative_time: true, question: "and sensitivity time from the decision"}
  - {label: lm_alt, case: Desensi_Decept_LM, overrides: ["scenario.x_e0=[3,0]", "scenario.x_w0=[2,1.15]"],
     question: "other reading: NoDecept_1 positions"}
  - {label: lm_long, case: Desensi_Decept_LM, overrides: ["scenario.t_max=20"], question: "still stuck at 20 s?"}
