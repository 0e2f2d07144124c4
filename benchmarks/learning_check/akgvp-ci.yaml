# Demo-world learning check: AKGVP-CI, 30k env steps (the demo tables' budget), tiny-scale random-init CLIP features.
# Needs: akgvp scenes build / episodes build --profile demo; akgvp features build --profile demo
#        --weights random-init --scale tiny; akgvp graph build --profile demo --weights random-init --scale tiny
world: synthetic
profile: demo
encoder: {name: clip-rn50, weights: random-init, scale: tiny}
navigator: {name: akgvp-ci}
train:
  total_steps: 30000
  workers: 1
  threads: 1
  envs_per_worker: 16
  rollout: 10
  lr: 1.0e-3
  val_every: 10000
  checkpoint_every: 5000
eval: {episodes: test}
seed: 0
# After run.sh: runs/<dir>/akgvp-ci-s0/eval/test-best/tde_scale.json holds the per-step TDE-scale
# histogram of the test evaluation (`akgvp evaluate` prints its distribution).
