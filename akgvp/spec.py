"""Experiment specs: one YAML file per paper table, expanded into one RunConfig per variant x seed.

A spec is composed by reference + overrides, never by deep inheritance::

    RunConfig defaults  <- base (a RunConfig YAML named by the spec)  <- spec.defaults
      <- world / profile (+ the profile's eval step limits)  <- budget[profile]  <- variant.overrides
      <- variant.budget[profile]
      <- encoder weights  <- seed

Every layer is validated by :meth:`RunConfig.model_validate` as it is applied, so an error names
the spec file and the field path of the layer that broke it (``variants[2].overrides.train.lr``).
The digest of a run is the SHA-256 of its resolved RunConfig's identity (:meth:`RunConfig.identity`:
defaults filled in, ``auto`` resolved, canonical JSON); :func:`akgvp.harness.identity.identify` folds the
content of every file the run reads into it: the identity the runner uses to skip finished runs,
reuse equal ones and resume killed ones (docs/harness.md, "Run identity").
"""

from __future__ import annotations

import copy
import hashlib
import json
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .errors import InputError, from_validation
from .fields import Float, ProfileName, Seed
from .io import read_yaml
from .profiles import PROFILES
from .rl.config import RunConfig

Family = Literal["main", "zeroshot", "pretraining", "components"]
#: Every family, in table order (I-IV); one MLflow experiment each.
FAMILIES: tuple[str, ...] = get_args(Family)

#: Pretrained weights of each encoder when a spec asks for ``pretrained``.
PRETRAINED_WEIGHTS: dict[str, str] = {"clip-rn50": "openai", "imagenet-rn50": "IMAGENET1K_V2"}


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class SearchParam(_Model):
    """One hyperparameter Optuna may tune (``akgvp sweep``)."""

    path: str = Field(description="Dotted RunConfig field path, e.g. 'train.lr' or 'train.entropy_coef'.")
    kind: Literal["float", "int", "categorical"] = Field(description="Optuna distribution type.")
    low: Float | None = Field(None, description="Lower bound (float/int).")
    high: Float | None = Field(None, description="Upper bound (float/int).")
    log: bool = Field(False, description="Sample on a log scale (float/int).")
    choices: list[Any] | None = Field(None, description="Values of a categorical parameter.")
    relative: bool = Field(False, description="'low' and 'high' are factors of the value the trial's resolved RunConfig holds at 'path' (the profile's budget included), so one range centres on each profile's own budget (float only).")

    @model_validator(mode="after")
    def _bounds(self) -> SearchParam:
        if self.kind == "categorical":
            if not self.choices:
                raise ValueError("non-empty 'choices' for a categorical parameter")
        elif self.low is None or self.high is None or self.low >= self.high:
            raise ValueError("'low' < 'high' for a float/int parameter")
        if self.relative and (self.kind != "float" or self.low <= 0):
            raise ValueError("a float with factors 0 < 'low' < 'high' for a relative parameter")
        return self


class SweepSpec(_Model):
    """What ``akgvp sweep`` tunes and on which number."""

    variant: str | None = Field(None, description="Variant (row) to tune; default the first one.")
    params: list[SearchParam] = Field(default_factory=list, description="The searchable hyperparameters.")
    objective: str = Field("SR", description="Metric of the evaluation on the val episodes to maximise.")
    intermediate: str = Field("val_SR", description="Training-log key reported to Optuna for pruning.")


class Variant(_Model):
    """One row of a table: a name and the RunConfig overrides that make it."""

    name: str = Field(min_length=1, description="Row label as printed in the table, e.g. 'AKGVP (CI)'.")
    reference: str | None = Field(None, description="Row key of the paper's published numbers (akgvp/harness/paper_tables.json); null = none.")
    columns: dict[str, str] = Field(default_factory=dict, description="Extra table cells of this row, e.g. {'Pre-training': 'CLIP', 'Frozen': 'yes'}.")
    diagnostic: bool = Field(False, description="A diagnostic row of ours, not a row of the paper (e.g. 'Random walk + Done gate'): the tables label it so and it never has a reference.")
    overrides: dict[str, Any] = Field(default_factory=dict, description="RunConfig overrides (nested dict) applied on top of the spec's defaults and budget.")
    budget: dict[str, dict[str, Any]] = Field(default_factory=dict, description="Per profile name: this row's own budget overrides, applied after 'overrides' (e.g. an unfrozen encoder is far slower).")

    @field_validator("budget")
    @classmethod
    def _budget_profiles(cls, v: dict) -> dict:
        return _profile_keys(v)

    @model_validator(mode="after")
    def _no_reference_when_diagnostic(self) -> Variant:
        if self.diagnostic and self.reference:
            raise ValueError(f"reference: null (a diagnostic row has no paper reference; given {self.reference!r})")
        return self


class ExperimentSpec(_Model):
    """One experiment family = one paper table."""

    family: Family = Field(description="Family name; one MLflow experiment per family.")
    table: Literal["I", "II", "III", "IV"] = Field(description="Paper table this family reproduces.")
    title: str = Field(description="Table caption.")
    world: Literal["synthetic", "thor", "savn"] = Field("synthetic", description="Which world's scenes.")
    profile: ProfileName = Field("demo", description="World scale: tiny | demo | paper-size.")
    weights: dict[str, str] = Field(default_factory=lambda: {"clip-rn50": "random-init", "imagenet-rn50": "random-init"}, description="Encoder weights per encoder name: 'random-init', 'pretrained', a tag or a file.")
    seeds: list[Seed] = Field(default_factory=lambda: [0, 1, 2], min_length=1, description="Seeds of every variant (the paper: triplicate); integers 0 ... 2**32 - 1.")
    base: str | None = Field(None, description="RunConfig YAML file (path relative to this spec) every run starts from.")
    defaults: dict[str, Any] = Field(default_factory=dict, description="RunConfig overrides shared by all variants.")
    budget: dict[str, dict[str, Any]] = Field(default_factory=dict, description="Per profile name: RunConfig overrides giving the training budget (e.g. {'tiny': {'train': {'total_steps': 300}}}).")
    columns: list[str] = Field(default_factory=list, description="Names of the extra table columns the variants fill (Table III/IV).")
    variants: list[Variant] = Field(min_length=1, description="The table rows.")
    sweep: SweepSpec = Field(default_factory=SweepSpec, description="Hyperparameters marked searchable for Optuna.")

    @field_validator("budget")
    @classmethod
    def _budget_profiles(cls, v: dict) -> dict:
        return _profile_keys(v)

    @field_validator("seeds")
    @classmethod
    def _unique_seeds(cls, v: list[int]) -> list[int]:
        if len(set(v)) != len(v):
            raise ValueError(f"seeds given once each, got {v}")
        return v

    @field_validator("variants")
    @classmethod
    def _unique_names(cls, v: list[Variant]) -> list[Variant]:
        names = [x.name for x in v]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"variant names given once each, repeated: {dup}")
        return v


def _profile_keys(budget: dict) -> dict:
    bad = sorted(set(budget) - set(PROFILES))
    if bad:
        raise ValueError(f"profile names {sorted(PROFILES)} as keys, got {bad}")
    return budget


@dataclass(frozen=True)
class RunJob:
    """One run of the matrix: a variant of a family with one seed, fully resolved."""

    family: str
    table: str
    variant: str
    seed: int
    cfg: RunConfig
    digest: str

    @property
    def run_name(self) -> str:
        """MLflow run name that reads like the table row: ``"Table I | AKGVP (CI) | seed 0"``."""
        return f"Table {self.table} | {self.variant} | seed {self.seed}"

    def run_dir(self, runs_root: str | Path) -> Path:
        """Deterministic folder of this run, so a rerun finds the checkpoint to resume."""
        return Path(runs_root) / self.family / slug(self.variant) / f"seed{self.seed}-{self.digest[:12]}"


def slug(text: str) -> str:
    """File-name-safe form of a row label: ``"AKGVP (CI)" -> "akgvp-ci"``."""
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "variant"


def deep_merge(base: dict, override: dict) -> dict:
    """``base`` updated by ``override`` recursively (dicts merge, everything else replaces)."""
    out = copy.deepcopy(base)
    for k, v in override.items():
        out[k] = deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


def digest(cfg: RunConfig) -> str:
    """SHA-256 hex of the canonical JSON of :meth:`RunConfig.identity` (the config part of a run's
    identity: defaults filled in, ``auto`` resolved; where the data lies and which device computes
    are left out). :func:`akgvp.harness.identity.identify` adds the content of the files the run reads."""
    blob = json.dumps(cfg.identity(), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    """Nested dict to dotted keys: ``{"train": {"lr": 1e-4}} -> {"train.lr": 1e-4}``."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _raise(file: Path, prefix: str, e: ValidationError, model: type[BaseModel] = RunConfig) -> None:
    err = from_validation(file, e, prefix, model)
    first = e.errors()[0]
    if model is ExperimentSpec and first["type"] == "extra_forbidden" and len(first["loc"]) == 1 and first["loc"][0] in RunConfig.model_fields:
        key = first["loc"][0]
        err = InputError(file, key, f"a spec field (one of {sorted(ExperimentSpec.model_fields)}); RunConfig fields "
                         f"such as {key!r} go under 'defaults:' (or a variant's 'overrides:')", key)
    raise err from None


def _read_yaml(path: Path) -> Any:
    return read_yaml(path, "an existing YAML file")


def load_spec(path: str | Path) -> ExperimentSpec:
    """Read and validate a spec file (not yet resolved; see :func:`expand`)."""
    path = Path(path)
    data = _read_yaml(path)
    if not isinstance(data, dict):
        raise InputError(path, "(top level)", "a mapping of spec fields", type(data).__name__)
    try:
        return ExperimentSpec.model_validate(data)
    except ValidationError as e:
        _raise(path, "", e, ExperimentSpec)
        raise  # unreachable


def _base_layer(spec: ExperimentSpec, spec_path: Path) -> dict:
    if spec.base is None:
        return {}
    base_path = (spec_path.parent / spec.base).resolve()
    data = _read_yaml(base_path) or {}
    try:
        RunConfig.model_validate(data)
    except ValidationError as e:
        _raise(base_path, "", e)
    return data


def _weights_for(spec: ExperimentSpec, encoder: str) -> str:
    w = spec.weights.get(encoder, "random-init")
    return PRETRAINED_WEIGHTS.get(encoder, w) if w == "pretrained" else w


def _apply(file: Path, prefix: str, acc: dict, layer: dict) -> dict:
    merged = deep_merge(acc, layer)
    try:
        RunConfig.model_validate(merged)
    except ValidationError as e:
        _raise(file, prefix, e)
    return merged


def resolve(spec: ExperimentSpec, spec_path: str | Path, variant: Variant, seed: int) -> RunConfig:
    """The RunConfig of ``variant`` with ``seed``, layers applied in the order of the module doc."""
    spec_path = Path(spec_path)
    i = spec.variants.index(variant)
    acc = _apply(spec_path, "base", {}, _base_layer(spec, spec_path))
    acc = _apply(spec_path, "defaults", acc, spec.defaults)
    steps, living = PROFILES[spec.profile].eval_steps  # the profile's limits, scaled to its grid
    acc = _apply(spec_path, "world", acc, {"world": spec.world, "profile": spec.profile,
                                           "eval": {"max_steps": steps, "max_steps_living_room": living}})
    acc = _apply(spec_path, f"budget.{spec.profile}", acc, spec.budget.get(spec.profile, {}))
    acc = _apply(spec_path, f"variants[{i}].overrides", acc, variant.overrides)
    acc = _apply(spec_path, f"variants[{i}].budget.{spec.profile}", acc, variant.budget.get(spec.profile, {}))
    encoder = RunConfig.model_validate(acc).encoder.name
    if "weights" not in variant.overrides.get("encoder", {}):
        acc = _apply(spec_path, "weights", acc, {"encoder": {"weights": _weights_for(spec, encoder)}})
    return RunConfig.model_validate(deep_merge(acc, {"seed": seed}))


def with_overrides(spec: ExperimentSpec, *, profile: str | None = None, world: str | None = None,
                   weights: dict[str, str] | None = None, seeds: list[int] | None = None,
                   variants: list[str] | None = None, data_root: str | None = None,
                   encoder_scale: str | None = None, detector: str | None = None,
                   file: str | Path | None = None) -> ExperimentSpec:
    """A copy of ``spec`` with the command line's switches applied (``--profile`` etc.).

    ``data_root``, ``encoder_scale`` and ``detector`` join the spec's ``defaults`` (a variant's
    own overrides still win)."""
    data = spec.model_dump()
    extra = {"data_root": None if data_root is None else str(data_root), "detector": detector,
             "encoder": None if encoder_scale is None else {"scale": encoder_scale}}
    data["defaults"] = deep_merge(data["defaults"], {k: v for k, v in extra.items() if v is not None})
    data.update({k: v for k, v in {"profile": profile, "world": world, "seeds": seeds}.items() if v is not None})
    if weights:
        data["weights"] = {**data["weights"], **weights}
    if variants:
        unknown = sorted(set(variants) - {v["name"] for v in data["variants"]})
        if unknown:
            raise InputError(file, "--variant", f"one of {[v['name'] for v in data['variants']]}", unknown)
        data["variants"] = [v for v in data["variants"] if v["name"] in variants]
    try:
        return ExperimentSpec.model_validate(data)
    except ValidationError as e:
        _raise(Path(file or "<command line>"), "", e, ExperimentSpec)
        raise


def expand(spec: ExperimentSpec, spec_path: str | Path) -> list[RunJob]:
    """Variants x seeds, in table order (variant-major)."""
    jobs = []
    for v in spec.variants:
        for seed in spec.seeds:
            cfg = resolve(spec, spec_path, v, seed)
            jobs.append(RunJob(spec.family, spec.table, v.name, seed, cfg, digest(cfg)))
    return jobs


def _field_exists(path: str) -> bool:
    model: type[BaseModel] | None = RunConfig
    for part in path.split("."):
        if model is None or part not in model.model_fields:
            return False
        ann = model.model_fields[part].annotation
        if ann is dict:
            return True  # free-form options (navigator.options.*), validated by the navigator
        model = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
    return model is None


def _check_navigators(spec_path: Path, spec: ExperimentSpec, jobs: list[RunJob]) -> None:
    from .policy import base

    try:
        names = base.navigator_names()
    except ImportError as e:  # a navigator module that does not import is reported, not hidden
        warnings.warn(f"navigator names not checked: the registry does not import ({e})", stacklevel=2)
        return
    if not names:
        return  # no navigator registered in this checkout yet
    rows = [v.name for v in spec.variants]
    for job in jobs:
        nav, i = job.cfg.navigator, rows.index(job.variant)
        if nav.name not in names:
            raise InputError(spec_path, f"variants[{i}].overrides.navigator.name", f"one of {names}", nav.name)
        try:
            base._REGISTRY[nav.name].Options.model_validate(nav.options)
        except ValidationError as e:
            _raise(spec_path, f"variants[{i}].overrides.navigator.options", e)


def check(path: str | Path) -> tuple[ExperimentSpec, list[RunJob]]:
    """Load, resolve and check a spec completely: every run's RunConfig, navigator names and
    options, searchable paths. Returns the spec and its expanded runs."""
    path = Path(path)
    spec = load_spec(path)
    jobs = expand(spec, path)
    _check_navigators(path, spec, jobs)
    names = [v.name for v in spec.variants]
    if spec.sweep.variant is not None and spec.sweep.variant not in names:
        raise InputError(path, "sweep.variant", f"one of {names}", spec.sweep.variant)
    for k, p in enumerate(spec.sweep.params):
        if not _field_exists(p.path):
            raise InputError(path, f"sweep.params[{k}].path", "a dotted RunConfig field path (e.g. 'train.lr')", p.path)
    for k, v in enumerate(spec.variants):
        missing = sorted(set(spec.columns) - set(v.columns))
        if missing:
            raise InputError(path, f"variants[{k}].columns", f"a value for each of {spec.columns}", missing)
    _check_weights(path, spec, jobs)
    _check_other_budgets(path, spec)
    return spec, jobs


def _check_weights(spec_path: Path, spec: ExperimentSpec, jobs: list[RunJob]) -> None:
    """Every run's encoder weights are 'random-init', 'inworld' (its file is checked where the run
    opens it: the pipeline makes it first), a known tag of the encoder or an existing file."""
    from .encoders.base import INWORLD, RANDOM_INIT
    from .encoders.registry import ENCODERS

    rows = [v.name for v in spec.variants]
    for job in jobs:
        e = job.cfg.encoder
        tags = getattr(ENCODERS.get(e.name), "tags", ())
        if e.weights in (RANDOM_INIT, INWORLD) or e.weights in tags or Path(e.weights).expanduser().is_file():
            continue
        i = rows.index(job.variant)
        field = f"variants[{i}].overrides.encoder.weights" if "weights" in spec.variants[i].overrides.get("encoder", {}) else f"weights.{e.name}"
        raise InputError(spec_path, field, f"'{RANDOM_INIT}', '{INWORLD}', 'pretrained', one of {list(tags)} or an existing weights file", e.weights)


def _check_other_budgets(spec_path: Path, spec: ExperimentSpec) -> None:
    """The budgets of profiles other than the spec's resolve too (``--profile`` would use them)."""
    others = sorted(({*spec.budget} | {p for v in spec.variants for p in v.budget}) - {spec.profile})
    for p in others:
        expand(spec.model_copy(update={"profile": p}), spec_path)
