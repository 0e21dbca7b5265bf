# Expert data vs the deceptive evader E_d (alpha_o J + alpha_d D): same distribution as generate.yaml.
#   learngame generate --config configs/generate_deceptive.yaml [--set episodes=N] [--out DIR] [--resume]
inherit: generate.yaml
out: runs/generate-deceptive
game:
  evader:
    strategy: deceptive
