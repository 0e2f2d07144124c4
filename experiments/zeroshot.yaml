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
  tiny:        # the test suite: a wiring check, not a learning one (why: docs/harness.md, "Budgets")
    train: {total_steps: 300, workers: 1, envs_per_worker: 1, rollout: 5, lr: 1.0e-2, entropy_coef: 0.05, val_every: 150, checkpoint_every: 150}
    eval: {batch: 32, max_steps: 30, max_steps_living_room: 30}
  demo:        # dvc repro on a 2-core laptop: all four tables x 3 seeds (why: docs/harness.md, "Budgets")
    train: {total_steps: 100000, workers: 1, envs_per_worker: 16, rollout: 10, lr: 1.0e-3, max_episode_steps: 100, val_every: 20000, checkpoint_every: 20000}
    eval: {batch: 64}
  paper-size:  # the paper: 6 M episodes x 30 steps, 12 A3C workers
    train: {total_steps: 180000000, workers: 12, envs_per_worker: 1, val_every: 1000000, checkpoint_every: 500000}
variants:
  - name: Baseline
    reference: Baseline
    overrides: {navigator: {name: baseline}}   # no Done gate: it learns when to stop from the
                                                # reward alone, in the family's budget (docs/navigators.md)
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
# lr and the entropy bonus are searched around the profile's own budget (relative: factors of the
# resolved value): 1e-5..1e-3 and 1e-3..0.05 at the released 1e-4 / 0.01 (paper-size), 1e-4..1e-2
# around the demo's 1e-3; around the tiny budget's 1e-2 / 0.05, where a fixed 1e-5..1e-3 left two
# trials' policies where they started (identical validation curves).
sweep:
  variant: AKGVP (Base)
  objective: SR
  intermediate: val_SR
  params:
    - {path: navigator.options.dropout, kind: float, low: 0.0, high: 0.5}
    - {path: train.lr, kind: float, low: 0.1, high: 10.0, log: true, relative: true}
    - {path: train.entropy_coef, kind: float, low: 0.1, high: 5.0, log: true, relative: true}
