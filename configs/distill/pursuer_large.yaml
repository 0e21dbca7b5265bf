# Risk-conditioned pursuer (P_o .. P_r in one network) from a large generated dataset; see large.yaml.
#   learngame distill --config configs/distill/pursuer_large.yaml --set dataset=DATA --out RUN
inherit: large.yaml
name: distill-pursuer-large
player: pursuer
expert: {strategy: rhc, settings: {}}
opponent: {strategy: rhc, settings: {}}
