"""The configuration of one run (one table cell of one seed): world, encoder, navigator,
training, evaluation. Experiment specs (:mod:`akgvp.spec`) expand into these.

The knowledge graph (M zones, epsilon of eq. 3) is not part of a RunConfig: it is a data artifact
built ahead by ``akgvp graph build --zones --epsilon``; a run reads it, and its M and epsilon are
logged from the artifact's manifest (:func:`akgvp.harness.identity.data_identity`), so MLflow says what
the run used."""

from __future__ import annotations

from typing import Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ..envs.config import RewardConfig
from ..fields import Float, Positive, PositiveFloat, ProfileName, Seed

#: What stands where the papers ran a detector (see ``RunConfig.detector``).
Detector = Literal["oracle", "none", "learned"]
DETECTORS: tuple[str, ...] = get_args(Detector)
#: How actions are read from the policy at evaluation (see ``EvalConfig.readings``).
Reading = Literal["sampled", "argmax"]
READINGS: tuple[str, ...] = get_args(Reading)
#: Encoder architecture scales (see ``EncoderConfig.scale``).
EncoderScale = Literal["auto", "full", "tiny"]
ENCODER_SCALES: tuple[str, ...] = get_args(EncoderScale)


#: RunConfig fields that say where a run's data lies or which device computes it, not what the
#: run is; ``detector_weights`` names a file whose content is identified instead
#: (:func:`akgvp.harness.identity.data_identity`). Left out of :meth:`RunConfig.identity`.
NOT_IDENTITY: dict = {"data_root": True, "detector_weights": True, "train": {"device", "matmul"}}
#: Train fields added after runs were logged: left out of the identity while unset (None), so a
#: store's runs keep their digests (and are skipped or resumed, not run again) across the change.
UNSET_NOT_IDENTITY: tuple[str, ...] = ("lr_final",)


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class EncoderConfig(_Model):
    """Which aligned encoder produced the features (paper III-A, Table III)."""

    name: Literal["clip-rn50", "imagenet-rn50"] = Field("clip-rn50", description="Encoder registry name.")
    weights: str = Field("openai", description="Weights tag ('openai', 'IMAGENET1K_V2'), a local file path, or 'random-init' (stamped everywhere).")
    frozen: bool = Field(True, description="Frozen encoder (features read from the store); False trains the trunk in the loop (Table III 'frozen: no').")
    scale: EncoderScale = Field("auto", description="Architecture scale: 'full' = the paper's RN50, 'tiny' = the narrow test net; 'auto' = the profile's.")

    def resolved_scale(self, profile: str) -> str:
        """The scale actually used: ``scale``, or the profile's when 'auto'."""
        from ..profiles import get_profile

        return get_profile(profile).encoder_scale if self.scale == "auto" else self.scale


class NavigatorConfig(_Model):
    """The navigator, by registry name, with its own options model."""

    name: str = Field("akgvp-base", description="Navigator registry name (see `akgvp.policy.navigator_names()`).")
    options: dict = Field(default_factory=dict, description="Options validated by the navigator's own Options model.")


class TrainConfig(_Model):
    """A3C training (paper IV-A; released code's values where the paper is silent)."""

    total_steps: Positive = Field(200_000, description="Budget in environment steps, summed over workers.")
    workers: Positive = Field(2, description="Asynchronous A3C workers (processes).")
    envs_per_worker: Positive = Field(16, description="Episodes each worker steps at once with the vectorized env.")
    rollout: Positive = Field(30, description="n-step rollout length per update (released code: num_steps 50 >= episode length).")
    max_episode_steps: Positive = Field(30, description="Episode length limit in training.")
    lr: PositiveFloat = Field(1e-4, description="Shared Adam learning rate.")
    lr_final: PositiveFloat | None = Field(None, description="If set, the learning rate falls linearly from lr at step 0 to this at total_steps (a departure, named in the tables); None: constant lr, as released.")
    gamma: Float = Field(0.99, description="Discount.")
    gae_tau: Float = Field(1.0, description="GAE lambda (released code: tau 1.0).")
    entropy_coef: Float = Field(0.01, description="Entropy bonus coefficient.")
    value_coef: Float = Field(0.5, description="Value-loss coefficient.")
    grad_clip: Float = Field(100.0, description="Gradient-norm clip.")
    val_every: Positive = Field(50_000, description="Validate on the val episodes every this many steps.")
    checkpoint_every: Positive = Field(25_000, description="Write an atomic checkpoint every this many steps.")
    bf16: bool = Field(False, description="bf16 autocast for the navigator's forward/backward on CPU.")
    device: str = Field("auto", pattern=r"^(auto|cpu|cuda(:\d+)?)$", description="Where the navigator, its rollouts, the loss and the optimiser run (train, validation, evaluation): auto (cuda if torch sees a GPU, else cpu) | cpu | cuda[:N]. The environment always runs on the CPU. Not part of a run's identity: a run resumes on another device.")
    matmul: Literal["auto", "torch", "onednn"] = Field("auto", description="Which library computes the navigator's fp32 products on the CPU (akgvp.kernels): torch's BLAS (MKL), oneDNN, or auto: the faster of the two on this machine, timed at start-up. Products in float: not part of a run's identity.")
    threads: Positive = Field(1, description="torch intra-op threads per worker (and for validation/evaluation); 1 avoids OpenMP spin contention when workers share cores.")
    zero_shot: bool = Field(False, description="Remove the 6 held-out categories from every training-time input: targets, graphs, detector reports, view features, priors, and model selection (val-seen) (Table II).")
    rewards: RewardConfig = Field(default_factory=RewardConfig, description="Reward settings.")


class EvalConfig(_Model):
    """Evaluation on the fixed episode lists."""

    episodes: Literal["test", "val", "zeroshot-test", "val-seen"] = Field("test", description="Which fixed episode list (val-seen: val episodes of the 16 seen categories, the zero-shot family's model selection).")
    max_steps: Positive = Field(100, description="Episode limit at evaluation.")
    max_steps_living_room: Positive = Field(200, description="Episode limit in living rooms.")
    readings: tuple[Reading, ...] = Field(("sampled", "argmax"), min_length=1, description="How actions are read from the policy at test time, each a full evaluation of the list: 'sampled' (multinomial, as the released code trains, and as a random walker must act) and 'argmax' (as the released code validates and tests: agents/agent.py action(training=False)). The first is the primary reading (metrics SR, SPL, ...; episodes.csv); the others add metrics with the suffix _<reading> (SR_argmax, ...) and episodes-<reading>.csv. Validation (checkpoint selection) uses the primary reading. Navigators that only sample (Random, the walker) skip argmax.")
    batch: Positive = Field(64, description="Episodes stepped at once.")
    bf16: bool = Field(False, description="bf16 autocast for the navigator's forward at evaluation (faster on AMX CPUs; numbers differ slightly from fp32).")
    proximity_success: bool = Field(False, description="Also report the paper's second success reading (IV-B, 'successful without discrimination' within 1.5 m of the goal when the episode ends): metrics SR_prox, SPL_prox, SR_L5_prox, SPL_L5_prox.")

    @field_validator("readings")
    @classmethod
    def _distinct(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        if len(set(v)) != len(v):
            raise ValueError(f"each reading at most once, got {list(v)}")
        return v


class RunConfig(_Model):
    """Everything one run needs. ``seed`` is the only source of randomness."""

    world: Literal["synthetic", "thor", "savn"] = Field("synthetic", description="Which world's scenes.")
    profile: ProfileName = Field("demo", description="World scale: tiny | demo | paper-size.")
    data_root: str | None = Field(None, description="Data root (default $AKGVP_DATA or ./data).")
    encoder: EncoderConfig = Field(default_factory=EncoderConfig, description="Aligned encoder.")
    navigator: NavigatorConfig = Field(default_factory=NavigatorConfig, description="Navigator.")
    train: TrainConfig = Field(default_factory=TrainConfig, description="Training.")
    eval: EvalConfig = Field(default_factory=EvalConfig, description="Evaluation.")
    detector: Detector = Field("oracle", description="What the detector reports (the papers ran Faster R-CNN / DETR): Obs.visible, read by the detection rows of Baseline/HOZ/L-sTDE/AKGVP-released and by every Done gate, and the current view's eq.-1 feature of AKGVP-Base/CI. 'oracle' = the world's ground-truth visibility (far stronger than a real detector); 'none' = nothing, so every navigator sees only the encoder's features, the target and the previous action; 'learned' = the detector pre-trained on the in-world corpus (`akgvp pretrain detector`, file: detector_weights) at its thresholds. EmbCLIP and Random never read it.")
    detector_weights: str | None = Field(None, description="Weights file of the learned detector (detector: learned); default <data>/<world>/<profile>/pretrained/detector.pt.")
    seed: Seed = Field(0, description="Seed of everything in this run (an integer 0 ... 2**32 - 1, as numpy takes it).")

    @model_validator(mode="after")
    def _released_rewards(self) -> RunConfig:
        """Fill the reward terms left ``None`` with the navigator's released values, so a
        validated config always holds the numbers it trains with (and hashes equal however it
        was spelled)."""
        from ..policy.base import navigator_class

        cls = navigator_class(self.navigator.name)
        if cls is not None:
            self.train.rewards = self.train.rewards.resolved(cls.released_reward)
        return self

    def identity(self) -> dict:
        """The run as its identity (canonical JSON-able dict): this config resolved — every
        default written out, the navigator's options through its own Options model,
        ``encoder.scale: auto`` as the profile's scale — without :data:`NOT_IDENTITY`. Two
        spellings of one run (``use_img: true`` written out or not, ``scale: auto`` or ``tiny`` on
        the tiny profile) give equal identities; :func:`akgvp.spec.digest` hashes it."""
        out = self.model_dump(mode="json", exclude=NOT_IDENTITY)
        out["encoder"]["scale"] = self.encoder.resolved_scale(self.profile)
        out["navigator"]["options"] = resolved_options(self.navigator)
        for key in UNSET_NOT_IDENTITY:  # fields added later: unset, a run keeps the digest it had before them
            if out["train"].get(key) is None:
                out["train"].pop(key, None)
        return out


def resolved_options(nav: NavigatorConfig) -> dict:
    """``nav.options`` with every default of the navigator's Options model filled in; the options
    as given when the navigator is unknown or they do not validate (the run reports that itself)."""
    from pydantic import ValidationError

    from ..policy.base import navigator_class

    cls = navigator_class(nav.name)
    if cls is None:
        return dict(nav.options)
    try:
        return cls.Options.model_validate(nav.options).model_dump(mode="json")
    except ValidationError:
        return dict(nav.options)
