# Deceptive evader E_d (paper defaults: alpha_o = 0, alpha_d = 1, pure-pursuit model of the pursuer) from a
# generated dataset of configs/generate_deceptive.yaml; see large.yaml.
#   learngame generate --config configs/generate_deceptive.yaml --set episodes=512 --set batch_size=256 --out DATA
#   learngame distill --config configs/distill/evader_ed_large.yaml --set dataset=DATA --out RUN
inherit: large.yaml
name: distill-evader-ed-large
player: evader
expert: {strategy: deceptive, settings: {}}
opponent: {strategy: rhc, settings: {}}
