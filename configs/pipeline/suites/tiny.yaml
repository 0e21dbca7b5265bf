# The evaluation of configs/pipeline/tiny.yaml: four sampled scenarios, one true rho each, the pipeline's
# published checkpoints (checkpoint:checkpoints/<name> is replaced by <out>/checkpoints/<name>).
name: eval-pipeline-tiny
seed: 5
scenarios:
  paper_cases: []
  sampled: 4
  scenario: {t_max: 6.0}
monte_carlo: {K: 1, kind: disc, radius: [0.0, 0.15]}
pursuers:
  - {name: pure pursuit, strategy: pure_pursuit}
  - {name: learned P (BC), strategy: "checkpoint:checkpoints/pursuer_risk_bc.pt"}
  - {name: learned P (DAgger), strategy: "checkpoint:checkpoints/pursuer_risk_dagger.pt"}
  - {name: learned P (fine-tuned), strategy: "checkpoint:checkpoints/pursuer_risk_finetuned.pt"}
evaders:
  - {name: flee, strategy: flee}
  - {name: learned E_o (DAgger), strategy: "checkpoint:checkpoints/evader_eo_dagger.pt"}
comparisons:
  - {player: pursuer, a: learned P (fine-tuned), b: learned P (DAgger)}
latency: {decisions: 0}
gallery: {pairs: 0}
figures: false
