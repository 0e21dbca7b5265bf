# Shielded vs unshielded learned policies (issue 20, docs/shield.md) on the default suite's episodes: the same
# 8 paper cases + 56 sampled scenarios, K = 2 true-rho draws (128 paired episodes per pairing). Each shielded
# entry is `shielded:<spec>` (the policy behind the look-ahead check on its OWN obstacle model, `project`
# fallback); the comparisons give the paired collision and capture differences of the shield.
#   learngame evaluate --config configs/eval/shield.yaml --out runs/eval-shield      (run from the repository root)
# Intervention rates and the split of the pursuer's collisions into nominal-constraint / rho != rho_bar causes
# are not in the harness report yet: benchmarks/shield_acceptance.py measures them on the same episodes.
inherit: default.yaml
name: eval-shield
pursuers:
  - {name: P_r, strategy: rhc}
  - {name: learned P (DAgger), strategy: "checkpoint:checkpoints/pursuer_risk_dagger.pt"}
  - {name: shielded learned P (DAgger), strategy: "shielded:checkpoint:checkpoints/pursuer_risk_dagger.pt",
     settings: {lookahead: 10, margin: 0.02, fallback: project}}
  - {name: learned P (fine-tuned), strategy: "checkpoint:checkpoints/pursuer_risk_finetuned.pt"}
  - {name: shielded learned P (fine-tuned), strategy: "shielded:checkpoint:checkpoints/pursuer_risk_finetuned.pt",
     settings: {lookahead: 10, margin: 0.02, fallback: project}}
  - {name: pure pursuit, strategy: pure_pursuit}
evaders:
  - {name: E_o, strategy: rhc}
  - {name: E_d, strategy: deceptive}
  - {name: learned E_o (DAgger), strategy: "checkpoint:checkpoints/evader_eo_dagger.pt"}
  - {name: learned E_d (DAgger), strategy: "checkpoint:checkpoints/evader_ed_dagger.pt"}
  - {name: shielded learned E_d (DAgger), strategy: "shielded:checkpoint:checkpoints/evader_ed_dagger.pt",
     settings: {lookahead: 10, margin: 0.02, fallback: project}}
  - {name: learned E_d (fine-tuned), strategy: "checkpoint:checkpoints/evader_ed_finetuned.pt"}
  - {name: shielded learned E_d (fine-tuned), strategy: "shielded:checkpoint:checkpoints/evader_ed_finetuned.pt",
     settings: {lookahead: 10, margin: 0.02, fallback: project}}
blocks:
  - name: shielded evaders
    pursuers: [P_r, learned P (DAgger), learned P (fine-tuned), pure pursuit]
    evaders: [learned E_d (DAgger), shielded learned E_d (DAgger), learned E_d (fine-tuned),
              shielded learned E_d (fine-tuned)]
  - name: shielded pursuers
    pursuers: [learned P (DAgger), shielded learned P (DAgger), learned P (fine-tuned),
               shielded learned P (fine-tuned)]
    evaders: [E_o, E_d, learned E_o (DAgger), learned E_d (DAgger), learned E_d (fine-tuned)]
comparisons:
  - {player: evader, a: shielded learned E_d (DAgger), b: learned E_d (DAgger)}
  - {player: evader, a: shielded learned E_d (fine-tuned), b: learned E_d (fine-tuned)}
  - {player: pursuer, a: shielded learned P (DAgger), b: learned P (DAgger)}
  - {player: pursuer, a: shielded learned P (fine-tuned), b: learned P (fine-tuned)}
deception: []
information: []
gallery: {pairs: 2, panels: 3}
