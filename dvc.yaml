# scenes -> episodes -> features (one per encoder) -> graph (one per encoder) -> the four
# families, each with its table. A family's runs are logged to MLflow (mlflow.db); its stage
# outputs are the run summary, the table files, its DVC metrics (SR/SPL/DTS per row) and plots
# (learning curves): tables, claims and figures under reports/<profile>/, the DVC metrics and plots
# under reports/metrics/ and reports/plots/ (one path whatever the profile, so experiments
# compare), and `dvc repro` reruns a family only when its spec, its data or the table code
# changed; the runner inside skips every run whose digest already FINISHED (a killed repro resumes).
vars:
  - params.yaml
stages:
  scenes:
    cmd: akgvp ${scenes_cmd} --profile ${profile}
    params: [profile, world, scenes_cmd]
    deps:
      - akgvp/profiles.py        # the profile's grid, frame sizes and splits (a new grid is a new world)
    outs:
      - data/${world}/${profile}/scenes
  episodes:
    cmd: akgvp episodes build --profile ${profile} --world ${world}
    deps:
      - data/${world}/${profile}/scenes
      - akgvp/envs/cli.py        # which lists are written (val-seen: the zero-shot family's selection)
      - akgvp/profiles.py        # how many episodes each list holds
    outs:
      - data/${world}/${profile}/episodes
  # In-world perception (akgvp/pretrain, docs/encoders.md): the corpus of scenes no navigation
  # split uses (the encoders' frames, and the detector's rendered at its own side), the three
  # pre-trainings on it (resumable: a killed stage continues from its <file>.resume), and the
  # detector's confidences of every navigation state, rendered at its side and cached once.
  # Their files are what `weights: inworld`, `imagenet_weights: inworld` and `detector: learned`
  # read; the stages run whatever those params say (DVC has no optional deps).
  corpus:
    cmd: akgvp corpus build --profile ${profile} --world ${world} --scale ${encoder_scale} --detector-size ${detector_size}
    params: [profile, encoder_scale, detector_size]
    deps:
      - akgvp/pretrain/corpus.py     # what a corpus scene holds
    outs:
      - data/${world}/${profile}/corpus
  pretrain:
    foreach:
      clip: {file: "clip-rn50${tag_suffix}.pt", code: akgvp/pretrain/clip.py}
      imagenet: {file: "imagenet-rn50${tag_suffix}.pt", code: akgvp/pretrain/imagenet.py}
    do:
      cmd: akgvp pretrain ${key} --profile ${profile} --world ${world} --scale ${encoder_scale} --out data/${world}/${profile}/pretrained/${item.file}
      params: [encoder_scale]
      deps:
        - data/${world}/${profile}/corpus
        - ${item.code}
        - akgvp/pretrain/cli.py      # its steps and lr
      outs:
        - data/${world}/${profile}/pretrained/${item.file}
        - data/${world}/${profile}/pretrained/${item.file}.stamp.json
  # The detector's trunk starts from the in-world ImageNet encoder (its spec's init: imagenet,
  # akgvp/pretrain/cli.py detector_spec), so it follows pretrain@imagenet.
  pretrain-detector:
    cmd: akgvp pretrain detector --profile ${profile} --world ${world} --scale ${encoder_scale} --size ${detector_size} --out data/${world}/${profile}/pretrained/detector.pt
    params: [encoder_scale, detector_size]
    deps:
      - data/${world}/${profile}/corpus
      - data/${world}/${profile}/pretrained/imagenet-rn50${tag_suffix}.pt
      - akgvp/pretrain/detector.py
      - akgvp/pretrain/cli.py        # the profile's DetectorSpec (detector_spec), steps and lr
    outs:
      - data/${world}/${profile}/pretrained/detector.pt
      - data/${world}/${profile}/pretrained/detector.pt.stamp.json
  detections:
    cmd: akgvp detections build --profile ${profile} --world ${world}
    deps:
      - data/${world}/${profile}/scenes
      - data/${world}/${profile}/pretrained/detector.pt
      - akgvp/pretrain/detections.py
    outs:
      - data/${world}/${profile}/detections
  features-clip:
    cmd: akgvp features build --profile ${profile} --world ${world} --encoder clip-rn50 --weights ${weights} --scale ${encoder_scale}
    params: [weights, encoder_scale]
    deps:
      - data/${world}/${profile}/scenes
      - data/${world}/${profile}/pretrained/clip-rn50${tag_suffix}.pt
    outs:
      - data/${world}/${profile}/features/clip-rn50${tag_suffix}@${weights}
  features-imagenet:
    cmd: akgvp features build --profile ${profile} --world ${world} --encoder imagenet-rn50 --weights ${imagenet_weights} --scale ${encoder_scale}
    params: [imagenet_weights, encoder_scale]
    deps:
      - data/${world}/${profile}/scenes
      - data/${world}/${profile}/pretrained/imagenet-rn50${tag_suffix}.pt
    outs:
      - data/${world}/${profile}/features/imagenet-rn50${tag_suffix}@${imagenet_weights}
  # Graphs from the oracle's reports (the labelled upper-bound row, `-S detector=oracle`) and from
  # the learned detector's (`+det-learned`, every other row of the demo).
  graph-clip:
    cmd: akgvp graph build --profile ${profile} --world ${world} --encoder clip-rn50 --weights ${weights} --scale ${encoder_scale} --zones ${zones} --no-figures
    params: [zones]
    deps:
      - data/${world}/${profile}/features/clip-rn50${tag_suffix}@${weights}
    outs:
      - data/${world}/${profile}/graphs/clip-rn50${tag_suffix}@${weights}
  graph-clip-learned:
    cmd: akgvp graph build --profile ${profile} --world ${world} --encoder clip-rn50 --weights ${weights} --scale ${encoder_scale} --zones ${zones} --no-figures --detector learned
    params: [zones]
    deps:
      - data/${world}/${profile}/features/clip-rn50${tag_suffix}@${weights}
      - data/${world}/${profile}/pretrained/detector.pt
      - data/${world}/${profile}/detections
    outs:
      - data/${world}/${profile}/graphs/clip-rn50${tag_suffix}@${weights}+det-learned
  graph-imagenet:
    cmd: akgvp graph build --profile ${profile} --world ${world} --encoder imagenet-rn50 --weights ${imagenet_weights} --scale ${encoder_scale} --zones ${zones} --no-figures
    params: [zones]
    deps:
      - data/${world}/${profile}/features/imagenet-rn50${tag_suffix}@${imagenet_weights}
    outs:
      - data/${world}/${profile}/graphs/imagenet-rn50${tag_suffix}@${imagenet_weights}
  graph-imagenet-learned:
    cmd: akgvp graph build --profile ${profile} --world ${world} --encoder imagenet-rn50 --weights ${imagenet_weights} --scale ${encoder_scale} --zones ${zones} --no-figures --detector learned
    params: [zones]
    deps:
      - data/${world}/${profile}/features/imagenet-rn50${tag_suffix}@${imagenet_weights}
      - data/${world}/${profile}/pretrained/detector.pt
      - data/${world}/${profile}/detections
    outs:
      - data/${world}/${profile}/graphs/imagenet-rn50${tag_suffix}@${imagenet_weights}+det-learned
  # What the encoders and the detector know about the test scenes, random-init against the
  # weights in use (docs/encoders.md: probe ROC-AUC, CLIP retrieval AP, detector AP / P / R).
  # The random-init stores it builds are not declared outs: with `-S weights=random-init` they
  # are features-clip's / features-imagenet's own (up to date, so not rebuilt here).
  perception:
    cmd: >-
      akgvp features build --profile ${profile} --world ${world} --encoder clip-rn50 --weights random-init --scale ${encoder_scale}
      && akgvp features build --profile ${profile} --world ${world} --encoder imagenet-rn50 --weights random-init --scale ${encoder_scale}
      && akgvp pretrain report --profile ${profile} --world ${world} --scale ${encoder_scale}
      --clip-weights random-init ${weights} --imagenet-weights random-init ${imagenet_weights} --out reports/${profile}
    params: [weights, imagenet_weights, encoder_scale]
    deps:
      - data/${world}/${profile}/scenes
      - data/${world}/${profile}/features/clip-rn50${tag_suffix}@${weights}
      - data/${world}/${profile}/features/imagenet-rn50${tag_suffix}@${imagenet_weights}
      - data/${world}/${profile}/pretrained/detector.pt
      - data/${world}/${profile}/detections
      - data/${world}/${profile}/episodes
      - akgvp/pretrain/report.py
    outs:
      - reports/${profile}/perception.md:
          cache: false
      - reports/${profile}/perception.json:
          cache: false
  # A family's stage runs its matrix and then writes its table from the same MLflow database, so
  # a stage that DVC skips (its spec, data and code unchanged) keeps its committed table: a fresh
  # clone has no mlflow.db, and a separate tables stage would write skipped families' tables empty.
  family:
    foreach:
      main: {spec: experiments/main.yaml, table: tableI-main}
      zeroshot: {spec: experiments/zeroshot.yaml, table: tableII-zeroshot}
      pretraining: {spec: ablations/pretraining.yaml, table: tableIII-pretraining}
      components: {spec: ablations/components.yaml, table: tableIV-components}
    do:
      cmd: >-
        akgvp run ${item.spec} --profile ${profile} --world ${world} --weights ${weights}
        --imagenet-weights ${imagenet_weights} --encoder-scale ${encoder_scale} --detector ${detector}
        --jobs ${jobs} --die-with-parent --summary reports/${profile}/runs/${key}.json
        && akgvp tables ${item.spec} --profile ${profile} --world ${world} --weights ${weights}
        --imagenet-weights ${imagenet_weights} --encoder-scale ${encoder_scale} --detector ${detector}
        --out reports/${profile}/tables --metrics-dir reports/metrics --plots-dir reports/plots
      params: [jobs, encoder_scale, detector]
      deps:
        - ${item.spec}
        - experiments/base.yaml
        - data/${world}/${profile}/episodes
        - data/${world}/${profile}/graphs/clip-rn50${tag_suffix}@${weights}
        - data/${world}/${profile}/graphs/imagenet-rn50${tag_suffix}@${imagenet_weights}
        - data/${world}/${profile}/graphs/clip-rn50${tag_suffix}@${weights}+det-learned
        - data/${world}/${profile}/graphs/imagenet-rn50${tag_suffix}@${imagenet_weights}+det-learned
        - data/${world}/${profile}/detections
        - akgvp/harness/tables.py
        - akgvp/harness/behaviour.py
        - akgvp/harness/budget.py
        - akgvp/harness/paper_tables.json
      # Tables live per profile (reports/<profile>/...), so `dvc exp run -S profile=tiny` writes
      # reports/tiny/ and never overwrites the committed demo reports in reports/demo/; the DVC
      # metrics and plots have one path for every profile (below), so experiments compare.
      outs:
        - reports/${profile}/runs/${key}.json:
            cache: false
        - reports/${profile}/tables/${item.table}.md:
            cache: false
        - reports/${profile}/tables/${item.table}.csv:
            cache: false
        - reports/${profile}/tables/${item.table}.tex:
            cache: false
        - reports/${profile}/tables/${item.table}-bars.png:
            cache: false
        - reports/${profile}/tables/${item.table}-curves.png:
            cache: false
        # Per row: how its test episodes went (near / far SR, how they ended, the actions taken),
        # and whether its budget is at the plateau of its validation curve on every seed.
        - reports/${profile}/tables/${item.table}-behaviour.md:
            cache: false
        - reports/${profile}/tables/${item.table}-behaviour.csv:
            cache: false
        - reports/${profile}/tables/${item.table}-budget.json:
            cache: false
        - reports/${profile}/tables/${item.table}-budget.png:
            cache: false
        # Per row: the validation curve (one line per validation, mean over seeds), drawn by the
        # top-level `plots:` below, one chart per family with its rows overlaid.
        - reports/plots/${key}.csv:
            cache: false
      # Per row: SR / SPL / DTS mean and std over seeds (fractions, metres), read from MLflow. One path
      # for every profile (the profile is a param), so `dvc exp show` / `dvc metrics diff` compare a
      # tiny experiment with the demo's committed numbers row by row.
      metrics:
        - reports/metrics/${key}.json:
            cache: false
  # Which of the paper's claims the tables support (akgvp/harness/paper_claims.py: the rules in its
  # docstring), from the four table CSVs the family stages wrote; the paper's numbers as reference.
  paper-claims:
    cmd: akgvp paper-claims --tables reports/${profile}/tables --out reports/${profile}
    deps:
      - reports/${profile}/tables/tableI-main.csv
      - reports/${profile}/tables/tableII-zeroshot.csv
      - reports/${profile}/tables/tableIII-pretraining.csv
      - reports/${profile}/tables/tableIV-components.csv
      - akgvp/harness/paper_claims.py
      - akgvp/harness/paper_tables.json
    outs:
      - reports/${profile}/claims.md:
          cache: false
      - reports/${profile}/claims.json:
          cache: false
  # The paper's Figure 3 from the same runs (akgvp/harness/figure3_report.py): AKGVP-CI, AKGVP-Base,
  # L-sTDE and Baseline at the spec's first seed, the first kitchen / living-room / bedroom episode
  # of Table I's test list (figure3.png) and of Table II's zero-shot list (figure3-zeroshot.png),
  # the episodes every run recorded to Rerun in MLflow. Reads the run folders and mlflow.db of the
  # family stages; their summaries (runs/<family>.json) change whenever a run does.
  figure3:
    cmd: >-
      akgvp figure3-report experiments/main.yaml experiments/zeroshot.yaml --profile ${profile} --world ${world}
      --weights ${weights} --imagenet-weights ${imagenet_weights} --encoder-scale ${encoder_scale} --detector ${detector}
      --out reports/${profile}
    params: [encoder_scale, detector]
    deps:
      - reports/${profile}/runs/main.json
      - reports/${profile}/runs/zeroshot.json
      - akgvp/harness/figure3_report.py
      - akgvp/harness/recordings.py
      - akgvp/viz/figure3.py
    outs:
      - reports/${profile}/figure3.png:
          cache: false
      - reports/${profile}/figure3-zeroshot.png:
          cache: false
# One chart per family: its rows' validation SR against env steps, overlaid (template
# .dvc/plots/rows.json: colour = row, dash = experiment in `dvc plots diff`). The files hold one
# line per validation, so no empty cell is drawn as a drop to 0.
plots:
  - "Table I (main), validation SR during training":
      template: rows
      x: step
      y: {reports/plots/main.csv: val_SR}
      x_label: env steps
      y_label: validation SR (mean over seeds)
  - "Table II (zero-shot), validation SR on seen targets during training":
      template: rows
      x: step
      y: {reports/plots/zeroshot.csv: val_SR}
      x_label: env steps
      y_label: validation SR on seen targets (mean over seeds)
  - "Table III (pre-training), validation SR during training":
      template: rows
      x: step
      y: {reports/plots/pretraining.csv: val_SR}
      x_label: env steps
      y_label: validation SR (mean over seeds)
  - "Table IV (components), validation SR during training":
      template: rows
      x: step
      y: {reports/plots/components.csv: val_SR}
      x_label: env steps
      y_label: validation SR (mean over seeds)
