"""Run configuration: one frozen dataclass, three profiles, one precedence rule.

Precedence, lowest first: dataclass defaults < profile < config file (TOML) < flags.
Method-specific hyperparameters live in each method's own ``Options`` and are set with
``--set name=value`` (or a ``[method]`` table in the config file); an option that is a
scale (the k points of ours) says its value per profile in its field's metadata.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from bench.augment import AUGMENTATIONS
from bench.errors import ConfigError, check_name
from bench.paths import default_cache_dir

NOT_ADDED = object()  # a setting that every stored run has had from the start


def _opt(default, help: str, *, choices: tuple = (), valid=None, identity: bool = True,
         before=NOT_ADDED):
    """A run setting and every fact about it, read by the parser (help, choices), the
    validator (choices, valid), `bench ls` and a sweep cell's identity (identity,
    before). ``valid``: (test, what the value must be), a range. ``identity``: whether
    the setting makes a run what it is (not where it ran or logged). ``before``: for a
    setting added after sweeps were first stored, the value runs had before it; at that
    value it is left out of a cell's identity, so an old store still resumes."""
    return field(default=default, metadata={"help": help, "choices": tuple(choices),
                                            "valid": valid, "identity": identity,
                                            "before": before})


def _within(low, high, words):
    return (lambda v: low <= v <= high, words)


POSITIVE = (lambda v: 0 < v < float("inf"), "a positive number")
AT_LEAST_ONE = (lambda v: v >= 1, ">= 1")


LR_SCHEDULES = ("constant", "cosine")

VAL_LABELS_HELP = ("full (every validation model), budget (as many labelled validation "
                   "images as labelled training images, from validation models chosen by "
                   "the label seed) or a number of validation images")


def validation_images(val_labels: str, labelled_images: int) -> int | None:
    """How many labelled validation images ``--val-labels`` keeps (None: all of them)."""
    if val_labels == "full":
        return None
    if val_labels == "budget":
        return labelled_images
    try:
        count = int(val_labels)
    except ValueError:
        count = 0
    if count < 1 or str(count) != val_labels.strip():
        raise ConfigError(f"--val-labels must be {VAL_LABELS_HELP}, got {val_labels!r}")
    return count


@dataclass(frozen=True)
class RunConfig:
    method: str = _opt("ours", "method name from the registry (bench ls)")
    dataset: str = _opt("default", "dataset spec name in datasets/ or a path to a TOML spec")
    category: str = _opt("car", "object family inside the dataset")
    labels: float = _opt(10.0, "percent of training models with viewpoint labels, 0 < x <= 100"
                         " (0: unsupervised, only for methods that support it)",
                         valid=_within(0, 100, "a percentage in [0, 100] (0: unsupervised)"))
    labelled_models: int = _opt(0, "labelled training models per category instead of a "
                                "percent (0: use --labels); labels then become the percent "
                                "this count is of the category's training models",
                                valid=(lambda v: v >= 0, ">= 0 (0: use --labels)"), before=0)
    views: int = _opt(0, "views per model used for training (0: all the dataset has)",
                      valid=(lambda v: v == 0 or v >= 2, ">= 2 (pairs need two views), or 0 "
                             "for all"))
    truncate_to_views: int = _opt(0, "if > 0, keep only as many training models as give the "
                                  "training set its size at this many views per model (the "
                                  "paper's multiview experiment uses 2)",
                                  valid=(lambda v: v >= 0, ">= 0"))
    seed: int = _opt(0, "seed for the initialisation and the draw order (numpy, torch, JAX); "
                     "also for the labelled subset unless --label-seed is set",
                     valid=(lambda v: 0 <= v < 2**32, ">= 0 and < 2**32 (numpy's seed range)"))
    label_seed: int = _opt(-1, "seed for which training models are labelled (and which "
                           "validation models, with --val-labels budget); -1: --seed",
                           valid=(lambda v: -1 <= v < 2**32, ">= 0 and < 2**32, or -1 for the "
                                  "same as --seed"), before=-1)
    val_labels: str = _opt("budget", f"labelled validation set: {VAL_LABELS_HELP}",
                           before="full")
    select: str = _opt("best", "best: keep the state with the best validation Acc@30 and stop "
                       "on plateaus (the stopping rule below); last: train max_steps steps "
                       "with no cut, no stopping and no selection, and test the last state",
                       choices=("best", "last"), before="best")
    profile: str = _opt("default", "smoke | default | paper")
    batch_size: int = _opt(64, "images per labelled batch and pairs per pair batch",
                           valid=AT_LEAST_ONE)
    lr: float = _opt(1e-3, "Adam learning rate (other Adam parameters at their defaults)",
                     valid=POSITIVE)
    augment: str = _opt("none", "none | light: viewpoint-preserving perturbations (zoom, gain, "
                        "noise) of every network input, never of a reconstruction target "
                        "(bench/augment.py); the paper trains with none",
                        choices=AUGMENTATIONS, before="none")
    width: int = _opt(8, "channels of the first convolution block (doubles per block)",
                      valid=_within(1, 1024, "in [1, 1024]"))  # what a network can be built with
    max_steps: int = _opt(5000, "step cap; early stopping should end most runs first",
                          valid=AT_LEAST_ONE)
    eval_every: int = _opt(100, "steps between validation evaluations", valid=AT_LEAST_ONE)
    patience: int = _opt(4, "evaluations without a validation gain of more than min_delta "
                         "before the learning rate is cut or, once it has been cut lr_drops "
                         "times, training stops", valid=AT_LEAST_ONE)
    min_delta: float = _opt(1.0, "validation Acc@30 points a gain must exceed to reset patience "
                            "(the best state is kept whatever the gain)",
                            valid=(lambda v: 0 <= v < float("inf"), ">= 0"))
    lr_drops: int = _opt(1, "times the learning rate is cut on a validation plateau before a "
                         "plateau ends the run (0: the first plateau ends it)",
                         valid=(lambda v: v >= 0, ">= 0"))
    lr_drop_factor: float = _opt(0.1, "what each cut multiplies the learning rate by",
                                 valid=(lambda v: 0 < v < 1, "in (0, 1)"))
    lr_schedule: str = _opt("constant", "constant | cosine: the learning rate over the run; "
                            "cosine falls from lr to 0 at max_steps (bench/run/learning_rate.py)",
                            choices=LR_SCHEDULES, before="constant")
    warmup_steps: int = _opt(0, "steps over which the learning rate first rises linearly "
                             "from 0 to lr", valid=(lambda v: v >= 0, ">= 0"), before=0)
    device: str = _opt("auto", "auto | cpu | cuda: where the networks run",
                       choices=("auto", "cpu", "cuda"), identity=False)
    threads: int = _opt(0, "CPU threads for torch/XLA (0: the cores this process may use)",
                        valid=_within(0, 1024, "in [0, 1024] (0: the cores this process may "
                                      "use)"), identity=False)
    compile: str = _opt("auto", "auto | on | off: compile the torch methods' training step "
                        "with torch.compile (kernels cached under the cache folder; eager "
                        "without a C++ compiler). auto: where a compiled step measured "
                        "faster on this kind of machine by enough to earn its compile back "
                        "within the run (make compile-verdicts measures it); else eager",
                        choices=("auto", "on", "off"), identity=False)
    precision: str = _opt("fp32", "fp32 | bf16: bf16 computes the networks in bfloat16 "
                          "(torch autocast, JAX dtype); it changes the numbers",
                          choices=("fp32", "bf16"), before="fp32")
    tracking_uri: str = _opt("", "MLflow tracking URI (default: sqlite store in results/)",
                             identity=False)
    experiment: str = _opt("viewbench", "MLflow experiment name", identity=False)
    cache_dir: str = _opt("", "rendered-dataset cache (default: $VIEWBENCH_CACHE or .cache/)",
                          identity=False)
    workers: int = _opt(2, "render worker processes", valid=AT_LEAST_ONE, identity=False)
    method_options: tuple = _opt((), "method hyperparameters as (name, value) pairs")

    def to_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out["method_options"] = dict(self.method_options)
        return out

    @classmethod
    def from_dict(cls, values: dict) -> RunConfig:
        """The inverse of :meth:`to_dict` (used for configs read back from JSON)."""
        values = dict(values)
        values["method_options"] = tuple(sorted(dict(values["method_options"]).items()))
        return cls(**values)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)


# Profiles change scale, never method behaviour. `default` is sized for a 2-core CPU. A
# method's own scale options say their value per profile themselves (Options field
# metadata "profiles", e.g. the points of ours).
PROFILES: dict[str, dict] = {
    "smoke": dict(help="tiny dataset and nets; seconds; for tests",
                  dataset="smoke", batch_size=8, width=4, max_steps=6, eval_every=3,
                  patience=2, min_delta=0.0, workers=1, compile="off"),
    "default": dict(help="32x32 images, C=8, k=64; a few minutes per run on a 2-core CPU",
                    dataset="default", batch_size=64, width=8, max_steps=5000,
                    eval_every=100, patience=4, lr_drops=1),
    "paper": dict(help="the paper's scale (64x64, C=32, k=256, ShapeNet-sized counts); a GPU",
                  dataset="paper", batch_size=64, width=32, max_steps=200000,
                  eval_every=1000, patience=30, lr_drops=0, min_delta=0.0),
}
# Flags that set a method option (the paper's λ is also a sweep axis): --lam X is --set lam=X.
METHOD_OPTION_FLAGS = ("lam",)


def resolve(overrides: dict | None = None, config_file: str | None = None,
            method_cls: type | None = None) -> RunConfig:
    """Apply defaults < profile < config file < overrides (flags). ``method_cls``: the
    method's class where it is not registered (the contract kit's tests)."""
    overrides = {k: v for k, v in (overrides or {}).items() if v is not None}
    from_file: dict = {}
    if config_file:
        try:
            from_file = tomllib.loads(Path(config_file).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
            raise ConfigError(f"cannot read config file {config_file}: {err}") from None
    # `method = "ours"` names the method; a `[method]` table holds its options
    method_table = from_file.pop("method", {})
    if isinstance(method_table, str):
        from_file["method"], method_table = method_table, {}
    if not isinstance(method_table, dict):
        raise ConfigError(f"{config_file}: method must be a method name or a [method] table "
                          f"of its options, got {method_table!r}")
    if not isinstance(from_file.get("profile", ""), str):
        raise ConfigError(f"{config_file}: profile takes a name, got {from_file['profile']!r}")
    profile = overrides.get("profile", from_file.get("profile", "default"))
    if profile not in PROFILES:
        raise ConfigError(f"unknown profile {profile!r}; known: {', '.join(PROFILES)}")
    kinds = {f.name: f.type for f in dataclasses.fields(RunConfig)}
    for key in list(from_file) + list(overrides):
        if key not in kinds and key not in METHOD_OPTION_FLAGS:
            raise ConfigError(f"unknown config key {key!r}")
    for key, value in from_file.items():
        _check_file_type(config_file, key, value, kinds.get(key, "str"))
    scale = {k: v for k, v in PROFILES[profile].items() if k != "help"}
    values = {**scale, **from_file, **overrides, "profile": profile}
    options = dict(method_table)
    for flag in METHOD_OPTION_FLAGS:  # lowest first: file, then the flag, then --set
        if values.get(flag) is not None:
            options[flag] = str(values.pop(flag))
    options.update(dict(values.get("method_options", ())))
    values["method_options"] = tuple(sorted(options.items()))
    if "lr" not in values:  # the method's own tuned learning rate, if it has one
        tuned = _method_learning_rate(values.get("method", RunConfig.method), method_cls)
        if tuned is not None:
            values["lr"] = tuned
    if values.get("labelled_models") and "labels" in values:
        raise ConfigError("give --labels or --labelled-models, not both")
    for key, kind in (("labels", float), ("lr", float), ("lr_drop_factor", float),
                      ("min_delta", float), ("views", int)):
        if key in values:  # 10 and 10.0 must give the same config (and sweep cell id)
            values[key] = kind(values[key])
    return RunConfig(**values)


def _method_learning_rate(name: str, method_cls: type | None) -> float | None:
    """The learning rate the method was tuned to; None for none, or for a name that is not
    registered (prepare says so, with the known names)."""
    if method_cls is None:
        from bench.errors import RegistryError
        from bench.registry import METHODS

        try:
            method_cls = METHODS.load(name)
        except RegistryError:
            return None
    return getattr(method_cls, "learning_rate", None)


KIND_WORDS = {"str": "a string", "int": "an integer", "float": "a number"}


def is_kind(kind: str, value, finite: bool = False) -> bool:
    """Whether a value read from TOML is of ``kind`` ("str", "int" or "float"; a float
    may be written as an integer, never as a bool; ``finite``: not inf or nan)."""
    if kind == "str":
        return isinstance(value, str)
    if isinstance(value, bool):
        return False
    if kind == "int":
        return isinstance(value, int)
    return isinstance(value, int | float) and (math.isfinite(value) or not finite)


def _check_file_type(config_file: str, key: str, value, kind: str) -> None:
    """A config file's ``key = value`` has the type of the RunConfig field it sets
    (TOML has types; a flag's text was already converted by the parser)."""
    if key in METHOD_OPTION_FLAGS:  # --lam takes a number or an expression such as 3*auto
        ok, wanted = is_kind("float", value) or is_kind("str", value), \
            "a number or an expression"
    elif kind in KIND_WORDS:
        ok, wanted = is_kind(kind, value), KIND_WORDS[kind]
    else:  # method_options: set through the [method] table
        ok, wanted = False, "a [method] table, not a top-level key"
    if not ok:
        raise ConfigError(f"{config_file}: {key} takes {wanted}, got {value!r}")


def parse_assignments(pairs: list[str]) -> tuple:
    """``["ema=0.99", "noise=0.1"]`` -> (("ema", 0.99), ("noise", 0.1))."""
    out = []
    for pair in pairs or []:
        if "=" not in pair:
            raise ConfigError(f"--set expects name=value, got {pair!r}")
        key, raw = pair.split("=", 1)
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out.append((key.strip(), value))
    return tuple(out)


def _coerce(name: str, default, value):
    kind = type(default)
    if kind is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"method option {name} takes true or false, got {value!r}")
    if kind in (int, float) and (isinstance(value, bool) or not isinstance(value, int | float)
                                 or not math.isfinite(value)
                                 or (kind is int and value != int(value))):
        wanted = "an integer" if kind is int else "a number"
        raise ConfigError(f"method option {name} takes {wanted}, got {value!r}")
    return kind(value)


def method_options(options_cls, cfg: RunConfig):
    """A method's frozen Options: defaults < the profile's scale settings < ``--set``.

    Unknown names and values of the wrong type are ConfigErrors, as is whatever the
    Options class itself rejects."""
    fields = {f.name: f for f in dataclasses.fields(options_cls)}
    values = {name: f.metadata["profiles"][cfg.profile] for name, f in fields.items()
              if cfg.profile in f.metadata.get("profiles", {})}
    for key, value in cfg.method_options:
        if key not in fields:
            known = ", ".join(fields) or "none"
            raise ConfigError(f"unknown option {key!r} for method {cfg.method}; known: {known}")
        values[key] = _coerce(key, fields[key].default, value)
        choices = fields[key].metadata.get("choices")
        if choices is not None and values[key] not in choices:
            raise ConfigError(f"method option {key} must be one of {', '.join(choices)}, "
                              f"got {values[key]!r}")
    try:
        return options_cls(**values)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"method {cfg.method}: {err}") from None


def method_option(cfg: RunConfig, name: str, default=None):
    """One explicitly set method option (e.g. lam, a sweep axis), or ``default``."""
    return dict(cfg.method_options).get(name, default)


def setting_facts() -> list[dict]:
    """Every run setting's facts, as `bench ls --json` lists them."""
    return [{"name": f.name, "default": f.default, "help": f.metadata["help"],
             "choices": list(f.metadata["choices"]),
             "valid": f.metadata["valid"][1] if f.metadata["valid"] else None,
             "in_cell_identity": f.metadata["identity"]}
            for f in dataclasses.fields(RunConfig) if f.name != "method_options"]


def validate(cfg: RunConfig) -> None:
    """Every setting in range and among its choices, or a ConfigError naming its flag
    (before anything runs)."""
    for f in dataclasses.fields(RunConfig):
        value, flag = getattr(cfg, f.name), f"--{f.name.replace('_', '-')}"
        valid, choices = f.metadata.get("valid"), f.metadata.get("choices")
        if valid and not valid[0](value):
            shown = value if isinstance(value, int) else f"{value:g}"
            raise ConfigError(f"{flag} must be {valid[1]}, got {shown}")
        if choices and value not in choices:
            raise ConfigError(f"{flag} must be one of {', '.join(choices)}, got {value!r}")
    validation_images(cfg.val_labels, 1)  # refuses a malformed --val-labels
    check_name("--experiment", cfg.experiment)
    if cfg.warmup_steps >= cfg.max_steps:
        raise ConfigError(f"--warmup-steps must be under --max-steps ({cfg.max_steps}), got "
                          f"{cfg.warmup_steps}")


def cache_dir(cfg: RunConfig | None = None) -> Path:
    if cfg is not None and cfg.cache_dir:
        return Path(cfg.cache_dir)
    return default_cache_dir()
