# Evader E_o from the same generated dataset as pursuer_large.yaml (the generator stores both players).
#   learngame distill --config configs/distill/evader_eo_large.yaml --set dataset=DATA --out RUN
inherit: large.yaml
name: distill-evader-eo-large
player: evader
expert: {strategy: rhc, settings: {}}
opponent: {strategy: rhc, settings: {}}
