# The default suite (the acceptance run behind docs/evaluation.md and docs/claims.md): the shipped checkpoints
# and the fine-tuning ablation arms against the RHC experts (also with the learned pursuer's clearance margin)
# and the baselines, on the paper's eight scenarios plus 56 held-out scenarios of the policies' training
# distribution, each with K = 2 true obstacle velocities (draw 0: the scenario's own): 128 paired episodes per
# pairing. configs/eval/full.yaml is the same design at 264 scenarios x K = 4.
#
# Seeds. 20261220 is the ACCEPTANCE seed: it draws these scenarios and true obstacles and is used for nothing
# else (no tuning, no selection). Selections were made on other seeds: fine-tuning's early stopping on
# eval.seed = 2000003 (held-out loss in the pursuer's own world), the choice among the RCS-risk variants on the
# selection suite configs/eval/selection.yaml (seed 20261219, sampled scenarios only).
#
# Regenerate docs/evaluation.md and docs/claims.md (one command):
#   learngame evaluate --config configs/eval/default.yaml --out runs/eval-default --doc docs/evaluation.md \
#     --claims docs/claims.md --no-progress
name: eval-default
seed: 20261220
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
  # the matched baseline: the expert with the fine-tuned pursuer's clearance margin (pursuer_loss.barrier_margin)
  - {name: P_r (margin 0.15), strategy: rhc, settings: {margin: 0.15}}
  - {name: learned P (DAgger), strategy: "checkpoint:checkpoints/pursuer_risk_dagger.pt"}
  - {name: learned P (BC), strategy: "checkpoint:checkpoints/pursuer_risk_bc.pt"}
  - {name: learned P (fine-tuned), strategy: "checkpoint:checkpoints/pursuer_risk_finetuned.pt"}
  # the fine-tuning ablation: {RCS risk on, off} x {barrier margin 0, 0.15}, all from learned P (DAgger)
  - {name: FT risk on / margin 0.15, strategy: "checkpoint:checkpoints/pursuer_ablation_risk_on_margin_m.pt"}
  - {name: FT risk off / margin 0.15, strategy: "checkpoint:checkpoints/pursuer_ablation_risk_off_margin_m.pt"}
  - {name: FT risk on / margin 0, strategy: "checkpoint:checkpoints/pursuer_ablation_risk_on_margin_0.pt"}
  - {name: FT risk off / margin 0, strategy: "checkpoint:checkpoints/pursuer_ablation_risk_off_margin_0.pt"}
  - {name: pure pursuit, strategy: pure_pursuit}
  # told the TRUE rho (value of information; the net deception gain subtracts their own gain)
  - {name: oracle P_r, strategy: "informed:rhc"}
  - {name: oracle P_o, strategy: "informed:rhc", Q: 0.0}   # informed, so no hedging: Q = 0
  - {name: oracle learned P, strategy: "informed:checkpoint:checkpoints/pursuer_risk_dagger.pt"}
  - {name: oracle learned P (Q=0), strategy: "informed:checkpoint:checkpoints/pursuer_risk_dagger.pt", Q: 0.0}
  - {name: informed pure pursuit, strategy: pure_pursuit}   # ignores rho_bar: his own informed twin
  # the risk/performance trade-off: the same strategy at a fixed Q (uncertainty model of the scenario)
  - {name: P_r (Q=0), strategy: rhc, Q: 0.0}
  - {name: P_r (Q=0.5), strategy: rhc, Q: 0.5}
  - {name: P_r (Q=1), strategy: rhc, Q: 1.0}
  - {name: P_r (Q=2.5), strategy: rhc, Q: 2.5}
  - {name: P_r (margin 0.15) (Q=0), strategy: rhc, settings: {margin: 0.15}, Q: 0.0}
  - {name: P_r (margin 0.15) (Q=0.5), strategy: rhc, settings: {margin: 0.15}, Q: 0.5}
  - {name: P_r (margin 0.15) (Q=1), strategy: rhc, settings: {margin: 0.15}, Q: 1.0}
  - {name: P_r (margin 0.15) (Q=2.5), strategy: rhc, settings: {margin: 0.15}, Q: 2.5}
  - {name: fine-tuned P (Q=0), strategy: "checkpoint:checkpoints/pursuer_risk_finetuned.pt", Q: 0.0}
  - {name: fine-tuned P (Q=0.5), strategy: "checkpoint:checkpoints/pursuer_risk_finetuned.pt", Q: 0.5}
  - {name: fine-tuned P (Q=1), strategy: "checkpoint:checkpoints/pursuer_risk_finetuned.pt", Q: 1.0}
  - {name: fine-tuned P (Q=2.5), strategy: "checkpoint:checkpoints/pursuer_risk_finetuned.pt", Q: 2.5}
  # behind the safety shield (docs/shield.md): his NOMINAL obstacle over a 10-step look-ahead, nearest safe heading
  - {name: shielded learned P (DAgger), strategy: "shielded:checkpoint:checkpoints/pursuer_risk_dagger.pt",
     settings: {lookahead: 10, margin: 0.02, fallback: project}}
  - {name: shielded learned P (fine-tuned), strategy: "shielded:checkpoint:checkpoints/pursuer_risk_finetuned.pt",
     settings: {lookahead: 10, margin: 0.02, fallback: project}}
evaders:
  - {name: E_o, strategy: rhc}
  - {name: E_d, strategy: deceptive}           # alpha_o = 0, alpha_d = 1 (the paper's)
  - {name: learned E_o (DAgger), strategy: "checkpoint:checkpoints/evader_eo_dagger.pt"}
  - {name: learned E_o (BC), strategy: "checkpoint:checkpoints/evader_eo_bc.pt"}
  - {name: learned E_d (DAgger), strategy: "checkpoint:checkpoints/evader_ed_dagger.pt"}
  - {name: learned E_d (BC), strategy: "checkpoint:checkpoints/evader_ed_bc.pt"}
  - {name: learned E_d (fine-tuned), strategy: "checkpoint:checkpoints/evader_ed_finetuned.pt"}
  - {name: flee, strategy: flee}
  # behind the safety shield: the TRUE obstacle she sees, 10-step look-ahead, nearest safe heading
  - {name: shielded learned E_d (DAgger), strategy: "shielded:checkpoint:checkpoints/evader_ed_dagger.pt",
     settings: {lookahead: 10, margin: 0.02, fallback: project}}
  - {name: shielded learned E_d (fine-tuned), strategy: "shielded:checkpoint:checkpoints/evader_ed_finetuned.pt",
     settings: {lookahead: 10, margin: 0.02, fallback: project}}
blocks:
  # the cross-play matrix: the main pursuers against the experts and the shipped evaders
  - name: main
    pursuers: [P_r, P_r (margin 0.15), learned P (DAgger), learned P (BC), learned P (fine-tuned), pure pursuit]
    evaders: [E_o, E_d, learned E_o (DAgger), learned E_o (BC), learned E_d (DAgger), learned E_d (BC),
              learned E_d (fine-tuned)]
  - name: ablation
    pursuers: [FT risk on / margin 0.15, FT risk off / margin 0.15, FT risk on / margin 0, FT risk off / margin 0]
    evaders: [E_o, learned E_o (DAgger)]
  - {name: baselines, pursuers: [learned P (DAgger), learned P (fine-tuned), pure pursuit], evaders: [flee]}
  # Q sweep of the expert (plain and margin-matched) and the fine-tuned pursuer
  - name: tradeoff
    pursuers: [P_r (Q=0), P_r (Q=0.5), P_r (Q=1), P_r (Q=2.5),
               P_r (margin 0.15) (Q=0), P_r (margin 0.15) (Q=0.5), P_r (margin 0.15) (Q=1), P_r (margin 0.15) (Q=2.5),
               fine-tuned P (Q=0), fine-tuned P (Q=0.5), fine-tuned P (Q=1), fine-tuned P (Q=2.5)]
    evaders: [E_o]
  - name: information
    pursuers: [oracle P_r, oracle P_o, oracle learned P, oracle learned P (Q=0), informed pure pursuit]
    evaders: [E_o, E_d, learned E_o (DAgger), learned E_d (DAgger), learned E_d (fine-tuned)]
  # the safety shield (issue 20): each shielded policy against the main block's opponents of its unshielded twin
  # (which plays them in the main block). 16 pairings; 4 of them against an expert (E_o, P_r) -- not against
  # E_d, the costliest expert (the learned E_d evaders are the deceptive opponents here). configs/eval/shield.yaml
  # plays these blocks alone.
  - name: shielded pursuers
    pursuers: [shielded learned P (DAgger), shielded learned P (fine-tuned)]
    evaders: [E_o, learned E_o (DAgger), learned E_d (DAgger), learned E_d (fine-tuned)]
  - name: shielded evaders
    pursuers: [P_r, learned P (DAgger), learned P (fine-tuned), pure pursuit]
    evaders: [shielded learned E_d (DAgger), shielded learned E_d (fine-tuned)]
comparisons:
  # ---- confirmatory: the report's family (Holm over all of them; one line each in docs/claims.md) ----
  - {player: pursuer, a: learned P (fine-tuned), b: P_r (margin 0.15), family: confirmatory, opponents: [E_o],
     claim: "the fine-tuned pursuer against the expert with his clearance margin (the matched baseline)"}
  - {player: pursuer, a: learned P (fine-tuned), b: P_r, family: confirmatory, opponents: [E_o],
     claim: "the fine-tuned pursuer against the expert without a margin (unmatched)"}
  - {player: pursuer, a: learned P (fine-tuned), b: learned P (DAgger), family: confirmatory, opponents: [E_o],
     claim: "fine-tuning against its distilled start"}
  - {player: pursuer, a: learned P (DAgger), b: P_r, family: confirmatory, opponents: [E_o],
     claim: "the distilled pursuer against his expert"}
  - {player: pursuer, a: FT risk on / margin 0.15, b: learned P (DAgger), family: confirmatory, opponents: [E_o],
     claim: "ablation arm risk on / margin 0.15 against its distilled start"}
  - {player: pursuer, a: FT risk off / margin 0.15, b: learned P (DAgger), family: confirmatory, opponents: [E_o],
     claim: "ablation arm risk off / margin 0.15 against its distilled start"}
  - {player: pursuer, a: FT risk on / margin 0, b: learned P (DAgger), family: confirmatory, opponents: [E_o],
     claim: "ablation arm risk on / margin 0 against its distilled start"}
  - {player: pursuer, a: FT risk off / margin 0, b: learned P (DAgger), family: confirmatory, opponents: [E_o],
     claim: "ablation arm risk off / margin 0 against its distilled start"}
  - {player: pursuer, a: FT risk on / margin 0.15, b: P_r (margin 0.15), family: confirmatory, opponents: [E_o],
     claim: "ablation arm risk on / margin 0.15 against the margin-matched expert"}
  - {player: pursuer, a: FT risk off / margin 0.15, b: P_r (margin 0.15), family: confirmatory, opponents: [E_o],
     claim: "ablation arm risk off / margin 0.15 against the margin-matched expert"}
  - {player: pursuer, a: FT risk on / margin 0, b: P_r, family: confirmatory, opponents: [E_o],
     claim: "ablation arm risk on / margin 0 against the expert with margin 0 (matched)"}
  - {player: pursuer, a: FT risk off / margin 0, b: P_r, family: confirmatory, opponents: [E_o],
     claim: "ablation arm risk off / margin 0 against the expert with margin 0 (matched)"}
  - {player: pursuer, a: FT risk on / margin 0.15, b: FT risk off / margin 0.15, family: confirmatory, opponents: [E_o],
     claim: "what the RCS risk adds at margin 0.15"}
  - {player: pursuer, a: FT risk on / margin 0, b: FT risk off / margin 0, family: confirmatory, opponents: [E_o],
     claim: "what the RCS risk adds at margin 0"}
  - {player: pursuer, a: FT risk off / margin 0.15, b: FT risk off / margin 0, family: confirmatory, opponents: [E_o],
     claim: "what the margin adds without the risk"}
  - {player: evader, a: learned E_d (fine-tuned), b: learned E_d (DAgger), family: confirmatory, opponents: [P_r],
     outcomes: [evader_collision, pursuer_collision], claim: "E_d fine-tuning against its distilled start"}
  - {player: evader, a: learned E_d (fine-tuned), b: E_d, family: confirmatory, opponents: [P_r],
     outcomes: [pursuer_collision], equivalence_margin: 0.05,
     claim: "the fine-tuned E_d deceives as much as her expert (equivalence within 5 pp)"}
  - {player: evader, a: learned E_o (DAgger), b: E_o, family: confirmatory, opponents: [P_r], outcomes: [capture],
     claim: "the distilled E_o against her expert"}
  # the safety shield on the deployed (fine-tuned) policies: what it changes, and that it costs no capture rate
  - {player: pursuer, a: shielded learned P (fine-tuned), b: learned P (fine-tuned), family: confirmatory,
     opponents: [E_o], outcomes: [pursuer_collision], claim: "the shield on the fine-tuned pursuer: his collisions"}
  - {player: pursuer, a: shielded learned P (fine-tuned), b: learned P (fine-tuned), family: confirmatory,
     opponents: [E_o], outcomes: [capture], equivalence_margin: 0.05,
     claim: "the shield costs the fine-tuned pursuer no capture rate (equivalence within 5 pp)"}
  - {player: evader, a: shielded learned E_d (fine-tuned), b: learned E_d (fine-tuned), family: confirmatory,
     opponents: [P_r], outcomes: [evader_collision], claim: "the shield on the fine-tuned E_d: her own collisions"}
  - {player: evader, a: shielded learned E_d (fine-tuned), b: learned E_d (fine-tuned), family: confirmatory,
     opponents: [P_r], outcomes: [capture], equivalence_margin: 0.05,
     claim: "the shield costs the fine-tuned E_d no capture rate (equivalence within 5 pp)"}
  # ---- exploratory ----
  - {player: pursuer, a: learned P (DAgger), b: P_r}
  - {player: pursuer, a: learned P (BC), b: P_r}
  - {player: pursuer, a: learned P (DAgger), b: learned P (BC)}
  - {player: pursuer, a: learned P (fine-tuned), b: learned P (DAgger)}
  - {player: pursuer, a: learned P (fine-tuned), b: P_r (margin 0.15)}
  - {player: pursuer, a: P_r (margin 0.15), b: P_r}
  - {player: pursuer, a: FT risk on / margin 0.15, b: learned P (fine-tuned)}
  - {player: pursuer, a: fine-tuned P (Q=0), b: P_r (margin 0.15) (Q=0)}
  - {player: pursuer, a: fine-tuned P (Q=0.5), b: P_r (margin 0.15) (Q=0.5)}
  - {player: pursuer, a: fine-tuned P (Q=1), b: P_r (margin 0.15) (Q=1)}
  - {player: pursuer, a: fine-tuned P (Q=2.5), b: P_r (margin 0.15) (Q=2.5)}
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
  # the first pair of a pursuer is the informed twin whose own gain the net deception gain subtracts
  - [P_r, oracle P_r]
  - [learned P (DAgger), oracle learned P]
  - [pure pursuit, informed pure pursuit]
  - [P_r, oracle P_o]
  - [learned P (DAgger), oracle learned P (Q=0)]
# the safety shield section: every opponent both play; the bounds (0 observed, 95% upper bound) in docs/claims.md
shield:
  - {player: evader, shielded: shielded learned E_d (DAgger), base: learned E_d (DAgger), expert: E_d,
     claim_opponents: [P_r], claim: "the shield keeps the distilled E_d out of the obstacle she sees"}
  - {player: evader, shielded: shielded learned E_d (fine-tuned), base: learned E_d (fine-tuned), expert: E_d,
     claim_opponents: [P_r], claim: "the shield keeps the fine-tuned E_d out of the obstacle she sees"}
  - {player: pursuer, shielded: shielded learned P (DAgger), base: learned P (DAgger), expert: P_r,
     claim_opponents: [E_o], claim: "no nominal-constraint collision of the shielded distilled pursuer"}
  - {player: pursuer, shielded: shielded learned P (fine-tuned), base: learned P (fine-tuned), expert: P_r,
     claim_opponents: [E_o], claim: "no nominal-constraint collision of the shielded fine-tuned pursuer"}
include_docs: [docs/expert_stalls.md]
latency: {decisions: 20}
gallery: {pairs: 3, panels: 3}
workers: 2
