"""The configuration of one run (one table cell of one seed): world, encoder, navigator,
training, evaluation. Experiment specs (:mod:`akgvp.spec`) expand into these.

The knowledge graph (M zones, epsilon of eq. 3) is not part of a RunConfig: it is a data artifact
built ahead by ``akgvp graph build --zones --epsilon``; a run reads it, and its M and epsilon are
logged from the artifact's manifest (:func:`akgvp.provenance.data_identity`), so MLflow says what
the run used."""

from __future__ import annotations

from typing import Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ..envs.config import RewardConfig

#: What stands where the papers ran a detector (see ``RunConfig.detector``).
Detector = Literal["oracle", "none", "learned"]
DETECTORS: tuple[str, ...] = get_args(Detector)
#: How actions are read from the policy at evaluation (see ``EvalConfig.readings``).
Reading = Literal["sampled", "argmax"]
READINGS: tuple[str, ...] = get_args(Reading)
#: Encoder architecture scales (see ``EncoderConfig.scale``).
EncoderScale = Literal["auto", "full", "tiny"]
ENCODER_SCALES: tuple[str, ...] = get_args(EncoderScale)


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

    total_steps: int = Field(200_000, ge=1, description="Budget in environment steps, summed over workers.")
    workers: int = Field(2, ge=1, description="Asynchronous A3C workers (processes).")
    envs_per_worker: int = Field(16, ge=1, description="Episodes each worker steps at once with the vectorized env.")
    rollout: int = Field(30, ge=1, description="n-step rollout length per update (released code: num_steps 50 >= episode length).")
    max_episode_steps: int = Field(30, ge=1, description="Episode length limit in training.")
    lr: float = Field(1e-4, gt=0, description="Shared Adam learning rate.")
    gamma: float = Field(0.99, description="Discount.")
    gae_tau: float = Field(1.0, description="GAE lambda (released code: tau 1.0).")
    entropy_coef: float = Field(0.01, description="Entropy bonus coefficient.")
    value_coef: float = Field(0.5, description="Value-loss coefficient.")
    grad_clip: float = Field(100.0, description="Gradient-norm clip.")
    val_every: int = Field(50_000, ge=1, description="Validate on the val episodes every this many steps.")
    checkpoint_every: int = Field(25_000, ge=1, description="Write an atomic checkpoint every this many steps.")
    bf16: bool = Field(False, description="bf16 autocast for the navigator's forward/backward on CPU.")
    device: str = Field("auto", pattern=r"^(auto|cpu|cuda(:\d+)?)$", description="Where the navigator, its rollouts, the loss and the optimiser run (train, validation, evaluation): auto (cuda if torch sees a GPU, else cpu) | cpu | cuda[:N]. The environment always runs on the CPU. Not part of a run's identity: a run resumes on another device.")
    threads: int = Field(1, ge=1, description="torch intra-op threads per worker (and for validation/evaluation); 1 avoids OpenMP spin contention when workers share cores.")
    zero_shot: bool = Field(False, description="Remove the 6 held-out categories from every training-time input: targets, graphs, detector reports, view features, priors, and model selection (val-seen) (Table II).")
    rewards: RewardConfig = Field(default_factory=RewardConfig, description="Reward settings.")


class EvalConfig(_Model):
    """Evaluation on the fixed episode lists."""

    episodes: Literal["test", "val", "zeroshot-test", "val-seen"] = Field("test", description="Which fixed episode list (val-seen: val episodes of the 16 seen categories, the zero-shot family's model selection).")
    max_steps: int = Field(100, ge=1, description="Episode limit at evaluation.")
    max_steps_living_room: int = Field(200, ge=1, description="Episode limit in living rooms.")
    readings: tuple[Reading, ...] = Field(("sampled", "argmax"), min_length=1, description="How actions are read from the policy at test time, each a full evaluation of the list: 'sampled' (multinomial, as the released code trains, and as a random walker must act) and 'argmax' (as the released code validates and tests: agents/agent.py action(training=False)). The first is the primary reading (metrics SR, SPL, ...; episodes.csv); the others add metrics with the suffix _<reading> (SR_argmax, ...) and episodes-<reading>.csv. Validation (checkpoint selection) uses the primary reading. Navigators that only sample (Random, the walker) skip argmax.")
    batch: int = Field(64, ge=1, description="Episodes stepped at once.")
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
    profile: str = Field("demo", description="World scale: tiny | demo | paper-size.")
    data_root: str | None = Field(None, description="Data root (default $AKGVP_DATA or ./data).")
    encoder: EncoderConfig = Field(default_factory=EncoderConfig, description="Aligned encoder.")
    navigator: NavigatorConfig = Field(default_factory=NavigatorConfig, description="Navigator.")
    train: TrainConfig = Field(default_factory=TrainConfig, description="Training.")
    eval: EvalConfig = Field(default_factory=EvalConfig, description="Evaluation.")
    detector: Detector = Field("oracle", description="What the detector reports (the papers ran Faster R-CNN / DETR): Obs.visible, read by the detection rows of Baseline/HOZ/L-sTDE/AKGVP-released and by every Done gate, and the current view's eq.-1 feature of AKGVP-Base/CI. 'oracle' = the world's ground-truth visibility (far stronger than a real detector); 'none' = nothing, so every navigator sees only the encoder's features, the target and the previous action; 'learned' = the detector pre-trained on the in-world corpus (`akgvp pretrain detector`, file: detector_weights) at its thresholds. EmbCLIP and Random never read it.")
    detector_weights: str | None = Field(None, description="Weights file of the learned detector (detector: learned); default <data>/<world>/<profile>/pretrained/detector.pt.")
    seed: int = Field(0, ge=0, le=2**32 - 1, strict=True, description="Seed of everything in this run (an integer 0 ... 2**32 - 1, as numpy takes it).")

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
