# Evader E_o (non-deceptive: her argmax uses the TRUE obstacle) against the RHC pursuer, whose Q is sampled
# per episode (P_o and P_r opponents).
#   learngame distill --config configs/distill/evader_eo.yaml --out runs/distill-evader-eo
inherit: base.yaml
name: distill-evader-eo
player: evader
expert: {strategy: rhc, settings: {}}
opponent: {strategy: rhc, settings: {}}
