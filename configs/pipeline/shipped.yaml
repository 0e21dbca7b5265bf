# The recipe of the shipped files (checkpoints/README.md "Commands", docs/evaluation.md): every checkpoint
# of checkpoints/ and the acceptance report, from nothing. It runs for hours on 2 cores (the 3072-episode
# dataset alone took ~38 min wall in two processes); check what it would run with
#   learngame pipeline --config configs/pipeline/shipped.yaml --dry-run
#   learngame pipeline --config configs/pipeline/shipped.yaml --out runs/pipeline-shipped [--resume]
# Its files land in <out>/checkpoints/ under the shipped names (the repository's checkpoints/ is never written).
#
# What it reproduces. Dataset chunks depend on (seed, chunk) alone: 3072 episodes in chunks of 512 are the six
# chunks the shipped generator run finished (it asked for 4096 and was stopped after 6 of 8); the E_d data is
# its first chunk of 256. The BC rounds (*_bc.pt) draw nothing from the DAgger mixture, so they follow from the
# data and the seed. Not bit-identical to the shipped files: the DAgger rounds (their mixture draws per rollout
# batch since issue 13, so the aggregates behind *_dagger.pt and evader_ed_dagger.pt differ) and the fine-tuned
# files (trained at commits 7dd35d4 / a0b7da8; HEAD's code gives other numbers on the same config), and with
# them the evaluation report. Overrides that were given on the shipped command lines are repeated here.
name: pipeline-shipped
out: runs/pipeline-shipped
seed: 0
stages:
  data:                 # RHC pursuer (Q sampled) vs RHC evader E_o; both players' decisions are stored
    job: generate
    config: configs/generate.yaml
    overrides: [episodes=3072, batch_size=512]
  data_ed:              # vs the deceptive evader E_d
    job: generate
    config: configs/generate_deceptive.yaml
    overrides: [episodes=256, batch_size=256]
  pursuer:              # BC + one DAgger round -> pursuer_risk_bc.pt (round 0)
    job: distill
    config: configs/distill/pursuer_large.yaml
    dataset: data
    overrides: [policy.memory=false]
  pursuer_refit:        # retrained from scratch on the BC + DAgger aggregate -> pursuer_risk_dagger.pt
    job: distill
    config: configs/distill/pursuer_large.yaml
    dataset: pursuer
    overrides: [dagger.rounds=0]
  evader_eo:
    job: distill
    config: configs/distill/evader_eo_large.yaml
    dataset: data
  evader_eo_refit:
    job: distill
    config: configs/distill/evader_eo_large.yaml
    dataset: evader_eo
    overrides: [dagger.rounds=0]
  evader_ed:            # BC -> evader_ed_bc.pt, + one DAgger round -> evader_ed_dagger.pt (no refit)
    job: distill
    config: configs/distill/evader_ed_large.yaml
    dataset: data_ed
  finetune_pursuer:     # RCS risk as a differentiable penalty, against the frozen learned E_o
    job: finetune
    config: configs/finetune/pursuer.yaml
    pursuer: pursuer_refit
    evader: evader_eo_refit
  ablation_risk_on_margin_m:
    job: finetune
    config: configs/finetune/ablation/risk_on_margin_m.yaml
    pursuer: pursuer_refit
    evader: evader_eo_refit
  ablation_risk_off_margin_m:
    job: finetune
    config: configs/finetune/ablation/risk_off_margin_m.yaml
    pursuer: pursuer_refit
    evader: evader_eo_refit
  ablation_risk_on_margin_0:
    job: finetune
    config: configs/finetune/ablation/risk_on_margin_0.yaml
    pursuer: pursuer_refit
    evader: evader_eo_refit
  ablation_risk_off_margin_0:
    job: finetune
    config: configs/finetune/ablation/risk_off_margin_0.yaml
    pursuer: pursuer_refit
    evader: evader_eo_refit
  finetune_evader_ed:   # E_d's payoff with the pure-pursuit model of him, against the frozen learned pursuer
    job: finetune
    config: configs/finetune/evader_ed.yaml
    pursuer: pursuer_refit
    evader: evader_ed
  evaluate:             # the acceptance suite (seed 20261220) on the files above -> <out>/evaluation.md, claims.md
    job: evaluate
    config: configs/eval/default.yaml
    doc: true
checkpoints:
  pursuer_risk_bc.pt: pursuer.bc
  pursuer_risk_dagger.pt: pursuer_refit
  pursuer_risk_finetuned.pt: finetune_pursuer
  pursuer_ablation_risk_on_margin_m.pt: ablation_risk_on_margin_m
  pursuer_ablation_risk_off_margin_m.pt: ablation_risk_off_margin_m
  pursuer_ablation_risk_on_margin_0.pt: ablation_risk_on_margin_0
  pursuer_ablation_risk_off_margin_0.pt: ablation_risk_off_margin_0
  evader_eo_bc.pt: evader_eo.bc
  evader_eo_dagger.pt: evader_eo_refit
  evader_ed_bc.pt: evader_ed.bc
  evader_ed_dagger.pt: evader_ed
  evader_ed_finetuned.pt: finetune_evader_ed
