# Deceptive evader E_d with the paper's pure deception (alpha_o = 0, alpha_d = 1, pure-pursuit model of the
# pursuer) against the RHC pursuer with sampled Q.
#   learngame distill --config configs/distill/evader_ed.yaml --out runs/distill-evader-ed
inherit: base.yaml
name: distill-evader-ed
player: evader
expert: {strategy: deceptive, settings: {alpha_o: 0.0, alpha_d: 1.0}}
opponent: {strategy: rhc, settings: {}}
