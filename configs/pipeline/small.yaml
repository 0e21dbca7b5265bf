# The whole chain on a small default, every stage with the real experts (RHC pursuer P_o..P_r with sampled Q,
# RHC evader E_o, deceptive evader E_d): the shipped recipe (shipped.yaml) with every size cut down.
# Measured: 34 min 42 s wall, 12 min 36 s CPU at load 5-13 on the shared 2 cores (README, "The whole chain in one
# command"): the aim of < 30 min wall holds only on a machine less loaded than that one was.
#   learngame pipeline --config configs/pipeline/small.yaml --out runs/pipeline-small
#   learngame pipeline --config configs/pipeline/small.yaml --out runs/pipeline-small --resume   # after a kill
inherit: shipped.yaml
name: pipeline-small
out: runs/pipeline-small
stages:
  data:
    overrides: [episodes=256, batch_size=128]
  data_ed:
    overrides: [episodes=96, batch_size=96]
  pursuer:
    overrides: [policy.memory=false, dagger.episodes=24, eval.episodes=12]
  pursuer_refit:
    overrides: [dagger.rounds=0, eval.episodes=12]
  evader_eo:
    overrides: [dagger.episodes=24, eval.episodes=12]
  evader_eo_refit:
    overrides: [dagger.rounds=0, eval.episodes=12]
  evader_ed:
    overrides: [dagger.episodes=24, eval.episodes=12]
  finetune_pursuer:
    overrides: [iterations=300, eval.episodes=32, eval.every=50]
  ablation_risk_on_margin_m: null
  ablation_risk_off_margin_m: null
  ablation_risk_on_margin_0: null
  ablation_risk_off_margin_0: null
  finetune_evader_ed:
    overrides: [iterations=300, eval.episodes=32, eval.every=50]
  evaluate:
    config: configs/pipeline/suites/small.yaml
checkpoints:
  pursuer_ablation_risk_on_margin_m.pt: null
  pursuer_ablation_risk_off_margin_m.pt: null
  pursuer_ablation_risk_on_margin_0.pt: null
  pursuer_ablation_risk_off_margin_0.pt: null
