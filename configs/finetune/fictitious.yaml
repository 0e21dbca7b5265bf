# Alternating best responses from the shipped fine-tuned pair (issue 21, item 4: fictitious play in its simplest,
# last-iterate form): the fine-tuned E_d best-responds to the fine-tuned pursuer (deception against his own
# rollout, differentiated through his network), then he to her, twice. Every round keeps the held-out weights with
# the highest win rate against the CURRENT opponent (eval.select=win), its start included; the trust regions pull
# toward the shipped files. Budget: 400 windows x 128 games per round (a quarter of the shipped fine-tuning's).
#   learngame finetune --config configs/finetune/fictitious.yaml --out runs/finetune-fictitious
# Its pursuer's exploitability against the shipped one's, on the default exploit games (docs/exploitability.md):
#   learngame exploit --config configs/exploit/fictitious.yaml --out runs/exploit-fictitious
inherit: evader_ed.yaml
name: finetune-fictitious
rounds: [evader, pursuer, evader, pursuer]
pursuer: {strategy: "checkpoint:checkpoints/pursuer_risk_finetuned.pt", gradient: true}
evader: {strategy: "checkpoint:checkpoints/evader_ed_finetuned.pt", gradient: true}
evader_loss: {pursuer_model: rollout}   # her model of him: his own positions N steps later (he is a policy)
iterations: 400
episodes: 128
optim: {lr: 0.0003, schedule: constant}
eval: {episodes: 128, every: 50, select: win}
