# Demo-world learning check: AKGVP-Base on in-world pre-trained CLIP features with the
# learned detector (detector: learned), 30k env steps (the demo budget of the main table). Needs: akgvp corpus build / pretrain clip /
# pretrain detector --profile demo --scale tiny; akgvp features build --profile demo --scale tiny
# --weights inworld; akgvp graph build --profile demo --scale tiny --weights inworld --detector learned
# (what `dvc repro` builds with the default params).
world: synthetic
profile: demo
encoder: {name: clip-rn50, weights: inworld, scale: tiny}
navigator: {name: akgvp-base}
detector: learned
train:
  total_steps: 30000
  workers: 1
  threads: 1
  envs_per_worker: 16
  rollout: 10
  lr: 1.0e-3
  val_every: 10000
  checkpoint_every: 10000
eval: {episodes: test}
seed: 0
