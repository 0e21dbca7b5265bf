# The recipe of the shipped files: every checkpoint of checkpoints/, docs/evaluation.md, docs/claims.md and the
# generated tables of checkpoints/README.md, from nothing (they ARE this config's output: checkpoints/README.md,
# "How they were made"). 6,833 s of CPU (1 h 54 min; 89 min wall in two processes on 2 cores: README).
#   learngame pipeline --config configs/pipeline/shipped.yaml --dry-run
#   OMP_NUM_THREADS=1 learngame pipeline --config configs/pipeline/shipped.yaml --out runs/pipeline-shipped [--resume]
#   learngame pipeline --config configs/pipeline/shipped.yaml --out runs/pipeline-shipped --resume \
#       --doc checkpoints/README.md --doc docs/evaluation.md --claims docs/claims.md   # runs nothing, writes the pages
# Its files land in <out>/checkpoints/ under the shipped names (the repository's checkpoints/ is never written).
#
# Dataset chunks depend on (seed, chunk) alone: 3072 RHC-vs-RHC episodes in chunks of 512 and 256 episodes against
# E_d. Overrides that were given on the earlier shipped command lines are kept here (policy.memory=false, the
# refits' dagger.rounds=0).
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
