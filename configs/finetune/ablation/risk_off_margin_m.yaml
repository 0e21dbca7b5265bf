# Ablation arm {RCS risk off, barrier margin m = 0.15} (see risk_on_margin_m.yaml).
inherit: ../pursuer.yaml
name: ablation-risk-off-margin-m
pursuer_loss: {risk_weight: 0.0}
