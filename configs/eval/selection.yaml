# The SELECTION suite of the fine-tuning ablation: which reading of the RCS risk (the paper's penalty at weight
# 1, three times the weight, a risk budget, the sensitivity restarted every window) to carry into the
# acceptance suite (configs/eval/default.yaml, seed 20261220). Seed 20261219, sampled scenarios only (no paper
# case, so no scenario is shared with the acceptance run), K = 2. Exploratory: nothing here is a claim.
# The variants are the runs of configs/finetune/ablation/*.yaml (not shipped; see checkpoints/README.md):
#   learngame finetune --config configs/finetune/ablation/<arm>.yaml --out runs/ablation/<arm>
#   learngame evaluate --config configs/eval/selection.yaml --out runs/eval-selection --doc docs/ablation_selection.md
inherit: default.yaml
name: eval-selection
seed: 20261219
scenarios: {paper_cases: [], sampled: 64}
pursuers:
  - {name: P_r (margin 0.15), strategy: rhc, settings: {margin: 0.15}}
  - {name: learned P (DAgger), strategy: "checkpoint:checkpoints/pursuer_risk_dagger.pt"}
  - {name: risk off, strategy: "checkpoint:runs/ablation/risk_off_margin_m/checkpoints/pursuer.pt"}
  - {name: risk on (weight 1), strategy: "checkpoint:runs/ablation/risk_on_margin_m/checkpoints/pursuer.pt"}
  - {name: risk weight 3, strategy: "checkpoint:runs/ablation/risk_w3_margin_m/checkpoints/pursuer.pt"}
  - {name: risk budget, strategy: "checkpoint:runs/ablation/risk_budget_margin_m/checkpoints/pursuer.pt"}
  - {name: risk horizon, strategy: "checkpoint:runs/ablation/risk_horizon_margin_m/checkpoints/pursuer.pt"}
evaders:
  - {name: E_o, strategy: rhc}
  - {name: learned E_o (DAgger), strategy: "checkpoint:checkpoints/evader_eo_dagger.pt"}
blocks: [{name: main}]
comparisons:
  - {player: pursuer, a: risk on (weight 1), b: risk off, outcomes: [capture, pursuer_collision]}
  - {player: pursuer, a: risk weight 3, b: risk off, outcomes: [capture, pursuer_collision]}
  - {player: pursuer, a: risk budget, b: risk off, outcomes: [capture, pursuer_collision]}
  - {player: pursuer, a: risk horizon, b: risk off, outcomes: [capture, pursuer_collision]}
  - {player: pursuer, a: risk off, b: learned P (DAgger), outcomes: [capture, pursuer_collision]}
  - {player: pursuer, a: risk off, b: P_r (margin 0.15), outcomes: [capture, pursuer_collision]}
deception: []
information: []
include_docs: []
latency: {decisions: 0}
gallery: {pairs: 0}
