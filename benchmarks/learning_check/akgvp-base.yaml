# Demo-world learning check: AKGVP-Base, 200k env steps, tiny-scale random-init CLIP features.
# Needs: akgvp scenes build / episodes build --profile demo; akgvp features build --profile demo
#        --weights random-init --scale tiny; akgvp graph build --profile demo --weights random-init --scale tiny
world: synthetic
profile: demo
encoder: {name: clip-rn50, weights: random-init, scale: tiny}
navigator: {name: akgvp-base}
train:
  total_steps: 200000
  workers: 1
  threads: 1
  envs_per_worker: 16
  rollout: 10
  lr: 1.0e-3
  val_every: 50000
  checkpoint_every: 25000
eval: {episodes: test}
seed: 0
