# Ablation arm {RCS risk on, barrier margin m = 0.15}: configs/finetune/pursuer.yaml as it is (the shipped
# recipe), under its own name. The four arms differ only in pursuer_loss.risk_weight (1 = on, 0 = off) and
# pursuer_loss.barrier_margin (0.15 = m, 0); every other setting, the seeds included, is pursuer.yaml's.
#   learngame finetune --config configs/finetune/ablation/risk_on_margin_m.yaml --out RUN
inherit: ../pursuer.yaml
name: ablation-risk-on-margin-m
