# Risk variant (selection only, see docs/evaluation.md): the arm {risk on, margin m} with 3x the risk weight.
inherit: risk_on_margin_m.yaml
name: ablation-risk-w3-margin-m
pursuer_loss: {risk_weight: 3.0}
