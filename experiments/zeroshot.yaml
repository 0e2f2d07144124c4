# Table II: zero-shot navigation (6 categories held out of training, tested on them only).
family: zeroshot
table: II
title: Zero-shot navigation performance comparison
world: synthetic
profile: demo
weights: {clip-rn50: inworld, imagenet-rn50: inworld}   # pre-trained on the in-world corpus (akgvp pretrain); "pretrained" = openai / IMAGENET1K_V2 (no download here)
seeds: [0, 1, 2]
base: base.yaml
defaults:
  train: {zero_shot: true}
  eval: {episodes: zeroshot-test}
budget:
  tiny:        # the test suite: seconds
    # a wiring check, not a learning one. Evaluation samples with per-episode Gumbel noise that
    # every row shares (common random numbers), so a near-uniform policy takes Random's actions.
    # With 4 envs x 10-step rollouts, 300 steps were 7 updates (3 by the first validation, whose
    # checkpoint won val ties), and while a policy is near uniform its actor bias gets nearly the same
    # gradient in every network from the same seeded trajectories: rows learned one action prior
    # (seed 0: L-sTDE, AKGVP released and CI byte-identical). 1 env x 5-step rollouts = 60 updates,
    # one validation at the end (best.pt = the trained weights); lr 2e-2 collapses rows onto one
    # deterministic policy. tests/test_conventions.py compares every pair of Table I's rows.
    train: {total_steps: 300, workers: 1, envs_per_worker: 1, rollout: 5, lr: 1.0e-2, val_every: 300, checkpoint_every: 150}
    eval: {batch: 32, max_steps: 30, max_steps_living_room: 30}
  demo:        # dvc repro on a 2-core laptop: all four tables x 3 seeds. 30k steps is 0.02 % of the
               # paper's budget, so lr is 10x the released 1e-4 and updates come every 10 steps
               # (benchmarks/learning_check: the released values learn nothing in that budget).
               # 30k was checked on validation after the move to the 0.25 m grid and the learned
               # detector (benchmarks/learning_check/budget.sh, seed 0, val SR every 10k up to 100k):
               # the gated AKGVP rows level off by 30k, HOZ / L-sTDE gain a few points by 50k; the
               # time goal of `make demo` (60-90 min on 2 cores) leaves no room for 50k x 3 seeds.
    train: {total_steps: 30000, workers: 1, envs_per_worker: 16, rollout: 10, lr: 1.0e-3, val_every: 10000, checkpoint_every: 5000}
    eval: {batch: 64}
  paper-size:  # the paper: 6 M episodes x 30 steps, 12 A3C workers
    train: {total_steps: 180000000, workers: 12, envs_per_worker: 1, val_every: 1000000, checkpoint_every: 500000}
variants:
  - name: Baseline
    reference: Baseline
    overrides: {navigator: {name: baseline}}
    budget:   # no Done gate: it must learn from the reward alone when to stop, which takes it
              # 50k-100k steps here (benchmarks/learning_check, baseline.yaml); at 30k it stays at
              # Random's level. The Steps column shows the longer budget.
      demo: {train: {total_steps: 100000, val_every: 25000}}
  - name: EmbCLIP
    reference: EmbCLIP
    overrides: {navigator: {name: embclip}}
  - name: HOZ
    reference: HOZ
    overrides: {navigator: {name: hoz}}
  - name: L-sTDE
    reference: L-sTDE
    overrides: {navigator: {name: lstde}}
  - name: AKGVP (Base)
    reference: AKGVP (Base)
    overrides: {navigator: {name: akgvp-base, options: {done_gate: true}}}   # released action_at_scale
  - name: AKGVP (CI)
    reference: AKGVP (CI)
    overrides: {navigator: {name: akgvp-ci, options: {done_gate: true}}}   # released action_at_scale
# akgvp sweep: tuned on val SR, pruned on the intermediate val SR. M zones and epsilon are not
# listed: the graph artifact is built ahead by `akgvp graph build --zones --epsilon`, not per run.
sweep:
  variant: AKGVP (Base)
  objective: SR
  intermediate: val_SR
  params:
    - {path: navigator.options.dropout, kind: float, low: 0.0, high: 0.5}
    - {path: train.lr, kind: float, low: 1.0e-5, high: 1.0e-3, log: true}
    - {path: train.entropy_coef, kind: float, low: 1.0e-3, high: 0.05, log: true}
