# Risk variant (selection only, see docs/evaluation.md): the arm {risk on, margin m} with the sensitivity
# restarted at every window (risk_time: horizon, the RHC expert's alternative reading of Sec. 5.1).
inherit: risk_on_margin_m.yaml
name: ablation-risk-horizon-margin-m
pursuer_loss: {risk_time: horizon}
