# Parameters of `dvc repro` (see docs/harness.md). Defaults: the demo profile on the embedded
# synthetic world, with encoders and a detector pre-trained in-world (stages corpus, pretrain@*:
# scenes no navigation split uses), because no pretrained weights can be downloaded here.
# Explicit alternatives: -S weights=random-init -S imagenet_weights=random-init -S detector=oracle.
# The real thing:
#   dvc exp run -S profile=paper-size -S world=thor -S "scenes_cmd=scenes collect --backend thor" \
#               -S weights=openai -S imagenet_weights=IMAGENET1K_V2
profile: demo
world: synthetic
scenes_cmd: scenes build            # how the world's scenes are made (synthetic: build; thor: collect)
weights: inworld                    # CLIP RN50: inworld (stage pretrain@clip) | random-init | openai | a weights file
imagenet_weights: inworld           # ImageNet RN50: inworld (stage pretrain@imagenet) | random-init | IMAGENET1K_V2 | a weights file
# Encoder architecture of the demo: the narrow nets of the same classes at 64 px, because a full
# RN50 costs ~45 min of a 2-core CPU per encoder to encode the demo world (benchmarks/features.py)
# and far more to pre-train; `-S encoder_scale=full -S tag_suffix=` for the paper's RN50.
encoder_scale: tiny                 # tiny | full | auto (the profile's)
tag_suffix: "-tiny"                 # encoder-tag suffix matching encoder_scale: "-tiny" (tiny) | "" (full)
detector: learned                   # what reports goal objects to every Done gate and detection row: learned (stage pretrain-detector) | oracle (ground truth) | none
# Side in px of the frames the learned detector reads, rendered at it (stages corpus, pretrain-detector,
# detections), independent of the encoders' 64 px; chosen on the corpus's held-out scenes
# (benchmarks/detector_variants.py, docs/encoders.md): 64 px with the FPN head beat 96 and 128 px at
# the budgets measured, so the detections read the scenes' stored frames.
detector_size: 64
zones: auto                         # M of the knowledge graphs; auto = the profile's (8; tiny: 4, its rooms are small)
jobs: 2                             # runs in parallel (process pool)
