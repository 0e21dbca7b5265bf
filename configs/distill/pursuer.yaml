# Risk-conditioned pursuer: one network for P_o (Q = 0) through strongly desensitized P_r. Q and the
# uncertainty model are sampled per episode (distribution.Q, Q_zero_prob, uncertainty_models) and are
# inputs of the policy (learngame.policies.features.pursuer_features). Expert: RHC pursuer (Algorithm 1);
# opponent: the RHC evader E_o.
#   learngame distill --config configs/distill/pursuer.yaml --out runs/distill-pursuer
inherit: base.yaml
name: distill-pursuer
player: pursuer
expert: {strategy: rhc, settings: {}}
opponent: {strategy: rhc, settings: {}}
