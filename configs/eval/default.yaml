# The default suite: the shipped checkpoints (checkpoints/*.pt) against the RHC experts and the baselines,
# on the paper's eight scenarios plus 56 held-out scenarios of the policies' training distribution, each
# with K = 2 true obstacle velocities (draw 0: the scenario's own): 128 paired episodes per pairing. Sized
# for < 10 min on 2 CPU cores; configs/eval/full.yaml is the same design at 264 scenarios x K = 4.
# Regenerate docs/evaluation.md:
#   learngame evaluate --config configs/eval/default.yaml --out runs/eval-default --doc docs/evaluation.md
name: eval-default
seed: 20240601
scenarios:
  paper_cases: [DOC_colli, Desensi_NoDecept_1, Desensi_NoDecept_2, Desensi_NoDecept_3, Desensi_heading,
                Decept_colli, Desensi_Decept, Desensi_Decept_LM]
  paper_overrides: {dt: 0.1}
  sampled: 56
  scenario: {u_c: 1.0, v_c: 0.6, eps: 0.3, r_o: 0.75, dt: 0.1, t_max: 12.0, relevance: logistic}
  distribution:          # configs/distill/base.yaml (the shipped policies' training distribution)
    x_p0: [[-0.5, -0.5], [0.5, 0.5]]
    x_e0: [[2.5, -1.0], [4.0, 1.0]]
    x_w0: [[1.5, -1.5], [3.0, 1.5]]
    rho_bar_speed: [0.1, 0.4]
    rho_bar_heading_deg: [-180.0, 180.0]
    rho_dev: [0.0, 0.15]
    uncertainty_models: [[rho_1, rho_2], [rho_1], [rho_2], [speed], [heading]]
    Q: [0.0, 2.0]
    Q_zero_prob: 0.2
monte_carlo: {K: 2, kind: disc, radius: [0.0, 0.15], keep_scenario_rho: true}
pursuers:
  - {name: P_r, strategy: rhc}                 # the RHC expert at the scenario's Q (P_o where Q = 0)
  - {name: learned P (DAgger), strategy: "checkpoint:checkpoints/pursuer_risk_dagger.pt"}
  - {name: learned P (BC), strategy: "checkpoint:checkpoints/pursuer_risk_bc.pt"}
  - {name: learned P (fine-tuned), strategy: "checkpoint:checkpoints/pursuer_risk_finetuned.pt"}
  - {name: pure pursuit, strategy: pure_pursuit}
  # told the TRUE rho (value of information)
  - {name: oracle P_r, strategy: "informed:rhc"}
  - {name: oracle learned P, strategy: "informed:checkpoint:checkpoints/pursuer_risk_dagger.pt"}
  # the risk/performance trade-off: the same strategy at a fixed Q (uncertainty model of the scenario)
  - {name: P_r (Q=0), strategy: rhc, Q: 0.0}
  - {name: P_r (Q=0.5), strategy: rhc, Q: 0.5}
  - {name: P_r (Q=1), strategy: rhc, Q: 1.0}
  - {name: P_r (Q=2.5), strategy: rhc, Q: 2.5}
  - {name: learned P (Q=0), strategy: "checkpoint:checkpoints/pursuer_risk_dagger.pt", Q: 0.0}
  - {name: learned P (Q=0.5), strategy: "checkpoint:checkpoints/pursuer_risk_dagger.pt", Q: 0.5}
  - {name: learned P (Q=1), strategy: "checkpoint:checkpoints/pursuer_risk_dagger.pt", Q: 1.0}
  - {name: learned P (Q=2.5), strategy: "checkpoint:checkpoints/pursuer_risk_dagger.pt", Q: 2.5}
  - {name: fine-tuned P (Q=0), strategy: "checkpoint:checkpoints/pursuer_risk_finetuned.pt", Q: 0.0}
  - {name: fine-tuned P (Q=0.5), strategy: "checkpoint:checkpoints/pursuer_risk_finetuned.pt", Q: 0.5}
  - {name: fine-tuned P (Q=1), strategy: "checkpoint:checkpoints/pursuer_risk_finetuned.pt", Q: 1.0}
  - {name: fine-tuned P (Q=2.5), strategy: "checkpoint:checkpoints/pursuer_risk_finetuned.pt", Q: 2.5}
evaders:
  - {name: E_o, strategy: rhc}
  - {name: E_d, strategy: deceptive}           # alpha_o = 0, alpha_d = 1 (the paper's)
  - {name: learned E_o (DAgger), strategy: "checkpoint:checkpoints/evader_eo_dagger.pt"}
  - {name: learned E_o (BC), strategy: "checkpoint:checkpoints/evader_eo_bc.pt"}
  - {name: learned E_d (DAgger), strategy: "checkpoint:checkpoints/evader_ed_dagger.pt"}
  - {name: learned E_d (BC), strategy: "checkpoint:checkpoints/evader_ed_bc.pt"}
  - {name: learned E_d (fine-tuned), strategy: "checkpoint:checkpoints/evader_ed_finetuned.pt"}
  - {name: flee, strategy: flee}
blocks:
  # the cross-play matrix: the main pursuers against the experts and the shipped evaders
  - name: main
    pursuers: [P_r, learned P (DAgger), learned P (BC), learned P (fine-tuned), pure pursuit]
    evaders: [E_o, E_d, learned E_o (DAgger), learned E_o (BC), learned E_d (DAgger), learned E_d (BC),
              learned E_d (fine-tuned)]
  - {name: baselines, pursuers: [learned P (DAgger), learned P (fine-tuned), pure pursuit], evaders: [flee]}
  # Q sweep of the expert, the distilled and the fine-tuned pursuer
  - name: tradeoff
    pursuers: [P_r (Q=0), P_r (Q=0.5), P_r (Q=1), P_r (Q=2.5),
               learned P (Q=0), learned P (Q=0.5), learned P (Q=1), learned P (Q=2.5),
               fine-tuned P (Q=0), fine-tuned P (Q=0.5), fine-tuned P (Q=1), fine-tuned P (Q=2.5)]
    evaders: [E_o, learned E_o (DAgger)]
  - name: information
    pursuers: [oracle P_r, oracle learned P]
    evaders: [E_o, E_d, learned E_o (DAgger), learned E_d (fine-tuned)]
comparisons:
  - {player: pursuer, a: learned P (DAgger), b: P_r}
  - {player: pursuer, a: learned P (BC), b: P_r}
  - {player: pursuer, a: learned P (DAgger), b: learned P (BC)}
  - {player: pursuer, a: learned P (fine-tuned), b: learned P (DAgger)}
  - {player: pursuer, a: learned P (fine-tuned), b: P_r}
  - {player: evader, a: learned E_o (DAgger), b: E_o}
  - {player: evader, a: learned E_o (BC), b: E_o}
  - {player: evader, a: learned E_o (DAgger), b: learned E_o (BC)}
  - {player: evader, a: learned E_d (DAgger), b: E_d}
  - {player: evader, a: learned E_d (BC), b: E_d}
  - {player: evader, a: learned E_d (DAgger), b: learned E_d (BC)}
  - {player: evader, a: learned E_d (fine-tuned), b: learned E_d (DAgger)}
  - {player: evader, a: learned E_d (fine-tuned), b: E_d}
deception:
  - [E_d, E_o]
  - [learned E_d (DAgger), learned E_o (DAgger)]
  - [learned E_d (fine-tuned), learned E_o (DAgger)]
information:
  - [P_r, oracle P_r]
  - [learned P (DAgger), oracle learned P]
latency: {decisions: 20}
gallery: {pairs: 3, panels: 3}

workers: 2
