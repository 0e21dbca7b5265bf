# Ablation arm {RCS risk on, barrier margin 0}: the barrier starts at his nominal rim (see risk_on_margin_m.yaml).
inherit: ../pursuer.yaml
name: ablation-risk-on-margin-0
pursuer_loss: {barrier_margin: 0.0}
