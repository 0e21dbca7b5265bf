# Ablation arm {RCS risk off, barrier margin 0} (see risk_on_margin_m.yaml).
inherit: ../pursuer.yaml
name: ablation-risk-off-margin-0
pursuer_loss: {risk_weight: 0.0, barrier_margin: 0.0}
