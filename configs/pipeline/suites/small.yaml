# The evaluation of configs/pipeline/small.yaml: the main cross-play block of configs/eval/default.yaml (the
# pipeline's distilled and fine-tuned players against the experts and each other) on the paper's eight
# scenarios plus 8 sampled ones, K = 2 true obstacles each (32 paired episodes per pairing); the suite's own
# seed (20261222: not the acceptance seed, not a training seed). checkpoint:checkpoints/<name> entries are the
# pipeline's files (<out>/checkpoints/<name>).
name: eval-pipeline-small
seed: 20261222
scenarios:
  paper_cases: [DOC_colli, Desensi_NoDecept_1, Desensi_NoDecept_2, Desensi_NoDecept_3, Desensi_heading,
                Decept_colli, Desensi_Decept, Desensi_Decept_LM]
  paper_overrides: {dt: 0.1}
  sampled: 8
  scenario: {u_c: 1.0, v_c: 0.6, eps: 0.3, r_o: 0.75, dt: 0.1, t_max: 12.0, relevance: logistic}
  distribution:          # configs/distill/base.yaml (the policies' training distribution)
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
  - {name: P_r, strategy: rhc}
  - {name: P_r (margin 0.15), strategy: rhc, settings: {margin: 0.15}}
  - {name: learned P (DAgger), strategy: "checkpoint:checkpoints/pursuer_risk_dagger.pt"}
  - {name: learned P (BC), strategy: "checkpoint:checkpoints/pursuer_risk_bc.pt"}
  - {name: learned P (fine-tuned), strategy: "checkpoint:checkpoints/pursuer_risk_finetuned.pt"}
  - {name: pure pursuit, strategy: pure_pursuit}
evaders:
  - {name: E_o, strategy: rhc}
  - {name: E_d, strategy: deceptive}
  - {name: learned E_o (DAgger), strategy: "checkpoint:checkpoints/evader_eo_dagger.pt"}
  - {name: learned E_o (BC), strategy: "checkpoint:checkpoints/evader_eo_bc.pt"}
  - {name: learned E_d (DAgger), strategy: "checkpoint:checkpoints/evader_ed_dagger.pt"}
  - {name: learned E_d (BC), strategy: "checkpoint:checkpoints/evader_ed_bc.pt"}
  - {name: learned E_d (fine-tuned), strategy: "checkpoint:checkpoints/evader_ed_finetuned.pt"}
  - {name: flee, strategy: flee}
blocks:
  - name: main
    pursuers: [P_r, P_r (margin 0.15), learned P (DAgger), learned P (BC), learned P (fine-tuned), pure pursuit]
    evaders: [E_o, E_d, learned E_o (DAgger), learned E_o (BC), learned E_d (DAgger), learned E_d (BC),
              learned E_d (fine-tuned)]
  - {name: baselines, pursuers: [learned P (DAgger), learned P (fine-tuned), pure pursuit], evaders: [flee]}
comparisons:
  - {player: pursuer, a: learned P (fine-tuned), b: P_r (margin 0.15), family: confirmatory, opponents: [E_o],
     claim: "the fine-tuned pursuer against the expert with his clearance margin (the matched baseline)"}
  - {player: pursuer, a: learned P (fine-tuned), b: learned P (DAgger), family: confirmatory, opponents: [E_o],
     claim: "fine-tuning against its distilled start"}
  - {player: pursuer, a: learned P (DAgger), b: P_r, family: confirmatory, opponents: [E_o],
     claim: "the distilled pursuer against his expert"}
  - {player: evader, a: learned E_o (DAgger), b: E_o, family: confirmatory, opponents: [P_r], outcomes: [capture],
     claim: "the distilled E_o against her expert"}
  - {player: evader, a: learned E_d (fine-tuned), b: learned E_d (DAgger), family: confirmatory, opponents: [P_r],
     outcomes: [evader_collision, pursuer_collision], claim: "E_d fine-tuning against its distilled start"}
  - {player: pursuer, a: learned P (DAgger), b: learned P (BC)}
  - {player: evader, a: learned E_d (DAgger), b: E_d}
deception:
  - [E_d, E_o]
  - [learned E_d (DAgger), learned E_o (DAgger)]
latency: {decisions: 5}
gallery: {pairs: 0}
workers: 2
