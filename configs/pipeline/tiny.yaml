# The whole chain in seconds, solver-free (used by tests/jobs/test_pipeline.py): pure pursuit vs a fleeing evader
# as the "experts", a 32-32 network, a few epochs, one DAgger round and its refit on the aggregate, a short
# fine-tuning of the pursuer against the learned evader, and a four-scenario evaluation of the published files.
#   learngame pipeline --config configs/pipeline/tiny.yaml --out runs/pipeline-tiny
name: pipeline-tiny
out: runs/pipeline-tiny
seed: 0
stages:
  data:
    job: generate
    config: configs/generate.yaml
    overrides: [episodes=16, batch_size=16, game.scenario.t_max=6.0, game.pursuer.strategy=pure_pursuit,
                game.evader.strategy=flee, record_lookahead=false]
  pursuer:
    job: distill
    config: configs/distill/tiny.yaml
    dataset: data
    overrides: [name=pipeline-tiny-pursuer, epochs=4, dagger.rounds=1, dagger.episodes=8, dagger.epochs=2,
                eval.episodes=6, plots=false]
  pursuer_refit:        # DAgger's "train on the aggregate" step (how the shipped *_dagger.pt were made)
    job: distill
    config: configs/distill/tiny.yaml
    dataset: pursuer
    overrides: [name=pipeline-tiny-pursuer-refit, epochs=4, dagger.rounds=0, eval.episodes=6, plots=false]
  evader:
    job: distill
    config: configs/distill/tiny.yaml
    dataset: data
    overrides: [name=pipeline-tiny-evader, player=evader, expert.strategy=flee, opponent.strategy=pure_pursuit,
                epochs=4, dagger.rounds=0, eval.episodes=6, plots=false]
  finetune_pursuer:
    job: finetune
    config: configs/finetune/tiny.yaml
    pursuer: pursuer_refit
    evader: evader
    overrides: [iterations=6, episodes=8, eval.episodes=6, eval.every=3]
  evaluate:
    job: evaluate
    config: configs/pipeline/suites/tiny.yaml
    doc: true
checkpoints:
  pursuer_risk_bc.pt: pursuer.bc
  pursuer_risk_dagger.pt: pursuer_refit
  pursuer_risk_finetuned.pt: finetune_pursuer
  evader_eo_dagger.pt: evader
