# The default suite's design at full size: 256 sampled scenarios (264 with the paper's eight), K = 4 true-rho
# draws per scenario, 1056 paired episodes per pairing. On 2 CPU cores about an hour; scale out with more
# workers (`--workers N`).
#   learngame evaluate --config configs/eval/full.yaml --out runs/eval-full --workers 2
inherit: default.yaml
name: eval-full
scenarios:
  sampled: 256
monte_carlo: {K: 4}
