# Table I: general navigation performance comparison (paper Sec. IV-B).
family: main
table: I
title: General navigation performance comparison
world: synthetic
profile: demo
weights: {clip-rn50: inworld, imagenet-rn50: inworld}   # pre-trained on the in-world corpus (akgvp pretrain); "pretrained" = openai / IMAGENET1K_V2 (no download here)
seeds: [0, 1, 2]
base: base.yaml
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
  - name: Random
    reference: Random
    overrides: {navigator: {name: random}}
    budget:   # nothing to learn: one update, then evaluation
      tiny: {train: {total_steps: 30}}
      demo: {train: {total_steps: 30}}
      paper-size: {train: {total_steps: 30}}
  - name: Random walk + Done gate
    reference: null
    diagnostic: true   # ours: uniform moves, Done exactly when the detector reports the target
                       # (the gated rows' gate and detector, no navigation): what the gate alone gives
    overrides: {navigator: {name: random-walk-gated}}
    budget:   # nothing to learn
      tiny: {train: {total_steps: 30}}
      demo: {train: {total_steps: 30}}
      paper-size: {train: {total_steps: 30}}
  - name: Shortest path + Done gate
    reference: null
    diagnostic: true   # ours, the ceiling: shortest paths through the target's success states, nearest
                       # first, Done at the first the detector reports (100 % with the oracle)
    overrides: {navigator: {name: shortest-path-gated}}
    budget:   # nothing to learn
      tiny: {train: {total_steps: 30}}
      demo: {train: {total_steps: 30}}
      paper-size: {train: {total_steps: 30}}
  - name: Baseline
    reference: Baseline
    overrides: {navigator: {name: baseline}}   # no Done gate: it learns when to stop from the
                                                # reward alone, in the family's budget (docs/navigators.md)
  - name: EmbCLIP
    reference: null   # not in the paper's Table I
    overrides: {navigator: {name: embclip}}
  - name: HOZ
    reference: HOZ
    overrides: {navigator: {name: hoz}}
  - name: L-sTDE
    reference: L-sTDE
    overrides: {navigator: {name: lstde}}
  - name: AKGVP (released code)
    reference: null
    overrides: {navigator: {name: akgvp-released}}
  - name: AKGVP (Base)
    reference: AKGVP (Base)
    overrides: {navigator: {name: akgvp-base, options: {done_gate: true}}}   # released action_at_scale
  - name: AKGVP (CI)
    reference: AKGVP (CI)
    overrides: {navigator: {name: akgvp-ci, options: {done_gate: true}}}   # released action_at_scale
  - name: AKGVP (CI), oracle detector
    reference: null
    diagnostic: true   # the upper bound of the row above: the same navigator reading the world's
                       # ground-truth visibility instead of the learned detector (gate, graphs, view)
    overrides: {navigator: {name: akgvp-ci, options: {done_gate: true}}, detector: oracle}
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
