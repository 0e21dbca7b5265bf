# Risk variant (selection only, see docs/evaluation.md): the arm {risk on, margin m} with a risk budget: no
# charge for window risk below 0.02 (the distilled pursuer's typical window risk is 0.05-0.13 at the start of
# training), ten times the weight above it (an exact-penalty reading of "keep the RCS risk within a budget").
inherit: risk_on_margin_m.yaml
name: ablation-risk-budget-margin-m
pursuer_loss: {risk_weight: 10.0, risk_budget: 0.02}
