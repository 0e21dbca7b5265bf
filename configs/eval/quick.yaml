# A small suite that runs in seconds: cheap strategies and the shipped learned policies, two paper cases
# plus four sampled scenarios, K = 2 true-rho draws. For tests and a first look:
#   learngame evaluate --quick --out runs/eval-quick
name: eval-quick
seed: 0
scenarios:
  paper_cases: [DOC_colli, Decept_colli]
  sampled: 4
  scenario: {t_max: 6.0}
monte_carlo: {K: 2, kind: disc, radius: [0.0, 0.15]}
pursuers:
  - {name: pure pursuit, strategy: pure_pursuit}
  - {name: learned P, strategy: "checkpoint:checkpoints/pursuer_risk_dagger.pt"}
  - {name: learned P (Q=0), strategy: "checkpoint:checkpoints/pursuer_risk_dagger.pt", Q: 0.0}
  - {name: learned P (Q=2), strategy: "checkpoint:checkpoints/pursuer_risk_dagger.pt", Q: 2.0}
  - {name: informed learned P, strategy: "informed:checkpoint:checkpoints/pursuer_risk_dagger.pt"}
evaders:
  - {name: flee, strategy: flee}
  - {name: learned E_o, strategy: "checkpoint:checkpoints/evader_eo_dagger.pt"}
  - {name: learned E_d, strategy: "checkpoint:checkpoints/evader_ed_dagger.pt"}
comparisons:
  - {player: pursuer, a: learned P, b: pure pursuit}
  - {player: evader, a: learned E_d, b: learned E_o}
deception: [[learned E_d, learned E_o]]
information: [[learned P, informed learned P]]
latency: {decisions: 5}
gallery: {pairs: 1, panels: 3}

