# The safety shield's part of the default suite alone (issue 20, docs/shield.md): the same entries, episodes
# (8 paper cases + 56 sampled scenarios, K = 2 true-rho draws: 128 paired episodes per pairing), comparisons and
# `shield` pairs as configs/eval/default.yaml, but only its two shield blocks (every shielded policy and its
# unshielded twin against the same opponents) and one game of the E_d expert, whose batch-1 latency is the
# evader shield's yardstick. Minutes instead of the default suite's ~40: for working on the shield. The report
# of record is the default suite's (docs/evaluation.md, section "Safety shield"): the pairings here are batched
# differently, so a learned policy's float32 rounding may change a few games.
#   learngame evaluate --config configs/eval/shield.yaml --out runs/eval-shield --no-progress
inherit: default.yaml
name: eval-shield
blocks:
  - name: shielded pursuers
    pursuers: [learned P (DAgger), shielded learned P (DAgger), learned P (fine-tuned), shielded learned P (fine-tuned)]
    evaders: [E_o, learned E_o (DAgger), learned E_d (DAgger), learned E_d (fine-tuned)]
  - name: shielded evaders
    pursuers: [P_r, learned P (DAgger), learned P (fine-tuned), pure pursuit]
    evaders: [learned E_d (DAgger), shielded learned E_d (DAgger), learned E_d (fine-tuned),
              shielded learned E_d (fine-tuned)]
  - {name: yardstick, pursuers: [pure pursuit], evaders: [E_d]}
deception: []
information: []
include_docs: []
gallery: {pairs: 2, panels: 3}
