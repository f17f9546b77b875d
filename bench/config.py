"""Run configuration: one frozen dataclass, three profiles, one precedence rule.

Precedence, lowest first: dataclass defaults < profile < config file (TOML) < flags.
Method-specific hyperparameters live in each method's own ``Config`` and are set with
``--set name=value`` (or a ``[method]`` table in the config file).
"""

from __future__ import annotations

import dataclasses
import json
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


def _opt(default, help: str, **kw):
    return field(default=default, metadata={"help": help, **kw})


@dataclass(frozen=True)
class RunConfig:
    method: str = _opt("ours", "method name from the registry (bench ls)")
    dataset: str = _opt("default", "dataset spec name in datasets/ or a path to a TOML spec")
    category: str = _opt("car", "object family inside the dataset")
    labels: float = _opt(10.0, "percent of training models with viewpoint labels, 0 < x <= 100"
                         " (0: unsupervised, only for methods that support it)")
    views: int = _opt(0, "views per model used for training (0: all the dataset has)")
    truncate_to_views: int = _opt(0, "if > 0, keep only as many training models as give the "
                                  "training set its size at this many views per model (the "
                                  "paper's multiview experiment uses 2)")
    lam: str = _opt("auto", "the paper's λ: 'auto' (labelled/unlabelled ratio), 'F*auto' "
                    "or a number")
    seed: int = _opt(0, "seed for numpy, torch and JAX, and for the labelled subset")
    profile: str = _opt("default", "smoke | default | paper")
    batch_size: int = _opt(64, "images per labelled batch and pairs per pair batch")
    lr: float = _opt(1e-3, "Adam learning rate (other Adam parameters at their defaults)")
    width: int = _opt(8, "channels of the first convolution block (doubles per block)")
    points: int = _opt(64, "k, number of 3D points in the embedding of 'ours'")
    recon_loss: str = _opt("l2", "reconstruction loss: l2 | perceptual | ssim")
    vgg_weights: str = _opt("", "path to VGG16 weights for the perceptual loss")
    max_steps: int = _opt(5000, "step cap; early stopping should end most runs first")
    eval_every: int = _opt(100, "steps between validation evaluations")
    patience: int = _opt(4, "evaluations without a validation gain of more than min_delta "
                         "before the learning rate is cut or, once it has been cut lr_drops "
                         "times, training stops")
    min_delta: float = _opt(1.0, "validation Acc@30 points a gain must exceed to reset patience "
                            "(the best state is kept whatever the gain)")
    lr_drops: int = _opt(1, "times the learning rate is cut on a validation plateau before a "
                         "plateau ends the run (0: the first plateau ends it)")
    lr_drop_factor: float = _opt(0.1, "what each cut multiplies the learning rate by")
    device: str = _opt("auto", "auto | cpu | cuda")
    threads: int = _opt(0, "CPU threads for torch/XLA (0: the cores this process may use)")
    tracking_uri: str = _opt("", "MLflow tracking URI (default: sqlite store in results/)")
    experiment: str = _opt("viewbench", "MLflow experiment name")
    cache_dir: str = _opt("", "rendered-dataset cache (default: $VIEWBENCH_CACHE or .cache/)")
    workers: int = _opt(2, "render worker processes")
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


# Profiles change scale, never method behaviour. `default` is sized for a 2-core CPU.
PROFILES: dict[str, dict] = {
    "smoke": dict(dataset="smoke", batch_size=8, width=4, points=8, max_steps=6,
                  eval_every=3, patience=2, min_delta=0.0, workers=1),
    "default": dict(dataset="default", batch_size=64, width=8, points=64, max_steps=5000,
                    eval_every=100, patience=4, lr_drops=1),
    "paper": dict(dataset="paper", batch_size=64, width=32, points=256, max_steps=200000,
                  eval_every=1000, patience=30, lr_drops=0, min_delta=0.0,
                  recon_loss="perceptual"),
}
PROFILE_HELP = {
    "smoke": "tiny dataset and nets; seconds; for tests",
    "default": "32x32 images, C=8, k=64; a few minutes per run on a 2-core CPU",
    "paper": "the paper's scale (64x64, C=32, ShapeNet-sized counts, perceptual loss); a GPU",
}


class ConfigError(ValueError):
    """A bad configuration value; the CLI prints it on one line and exits with 2."""


def resolve(overrides: dict | None = None, config_file: str | None = None) -> RunConfig:
    """Apply defaults < profile < config file < overrides (flags)."""
    overrides = {k: v for k, v in (overrides or {}).items() if v is not None}
    from_file: dict = {}
    if config_file:
        try:
            from_file = tomllib.loads(Path(config_file).read_text())
        except (OSError, tomllib.TOMLDecodeError) as err:
            raise ConfigError(f"cannot read config file {config_file}: {err}") from None
    method_table = from_file.pop("method", {})
    profile = overrides.get("profile", from_file.get("profile", "default"))
    if profile not in PROFILES:
        raise ConfigError(f"unknown profile {profile!r}; known: {', '.join(PROFILES)}")
    known = {f.name for f in dataclasses.fields(RunConfig)}
    for key in list(from_file) + list(overrides):
        if key not in known:
            raise ConfigError(f"unknown config key {key!r}")
    values = {**PROFILES[profile], **from_file, **overrides, "profile": profile}
    options = dict(method_table)
    options.update(dict(values.get("method_options", ())))
    values["method_options"] = tuple(sorted(options.items()))
    values["lam"] = str(values.get("lam", "auto"))
    for key, kind in (("labels", float), ("lr", float), ("lr_drop_factor", float),
                      ("min_delta", float), ("views", int)):
        if key in values:  # 10 and 10.0 must give the same config (and sweep cell id)
            values[key] = kind(values[key])
    return RunConfig(**values)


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


def method_config(config_cls, options: tuple):
    """Build a method's own frozen Config from ``--set`` pairs, rejecting unknown names."""
    names = {f.name: f for f in dataclasses.fields(config_cls)}
    kwargs = {}
    for key, value in options:
        if key not in names:
            raise ConfigError(f"unknown method option {key!r}; known: {', '.join(names)}")
        kwargs[key] = type(names[key].default)(value)
    return config_cls(**kwargs)


def paper_lambda(lam: str, labelled: int, unlabelled: int) -> float:
    """λ of the paper's loss, whose two terms are sums over whole sets.

    'auto' is the paper's choice, labelled / unlabelled images, so that summed over the
    sets both terms weigh the same. With no unlabelled images (100% labels) the pair set
    is the labelled set itself and equal weight means λ = 1. ``"3*auto"`` scales it.
    """
    scale, _, rest = lam.rpartition("*") if "*" in lam else ("1", "", lam)
    try:
        factor = float(scale)
        value = (1.0 if unlabelled == 0 else labelled / unlabelled) if rest == "auto" \
            else float(rest)
    except ValueError:
        raise ConfigError(f"--lam must be 'auto', 'F*auto' or a number, got {lam!r}") from None
    value *= factor
    if not value >= 0:
        raise ConfigError(f"--lam must be >= 0, got {lam!r}")
    return value


def recon_weight(lam: str, labelled: int, unlabelled: int) -> float:
    """The weight w on the per-batch *mean* reconstruction loss that reproduces the paper.

    Sum form: Σ_T sup + λ Σ_{T∪U} rec = |T|·mean(sup) + λ(|T|+|U|)·mean(rec); divided by
    |T| this is mean(sup) + w·mean(rec) with w = λ(|T|+|U|)/|T|. For 'auto' that gives
    w = (|T|+|U|)/|U|: about 1 at 1-10% labels and 1 at 100%. Without labels (|T| = 0)
    only the reconstruction term is left and w = 1.
    """
    value = paper_lambda(lam, labelled, unlabelled)
    if labelled == 0:
        return 1.0
    return value * (labelled + unlabelled) / labelled


def validate(cfg: RunConfig) -> None:
    if not (0 <= cfg.labels <= 100):
        raise ConfigError(f"--labels is a percentage in (0, 100], got {cfg.labels:g}")
    if cfg.views < 0 or cfg.views == 1:
        raise ConfigError(f"--views must be >= 2 (pairs need two views), got {cfg.views}")
    if cfg.batch_size < 1 or cfg.max_steps < 1 or cfg.eval_every < 1 or cfg.patience < 1:
        raise ConfigError("batch_size, max_steps, eval_every and patience must be >= 1")
    if cfg.min_delta < 0:
        raise ConfigError(f"--min-delta must be >= 0, got {cfg.min_delta:g}")
    if cfg.lr_drops < 0 or not 0 < cfg.lr_drop_factor < 1:
        raise ConfigError(f"--lr-drops must be >= 0 and --lr-drop-factor in (0, 1), got "
                          f"{cfg.lr_drops} and {cfg.lr_drop_factor:g}")
    if cfg.recon_loss not in ("l2", "perceptual", "ssim"):
        raise ConfigError(f"--recon-loss must be l2, perceptual or ssim, got {cfg.recon_loss!r}")
    if cfg.device not in ("auto", "cpu", "cuda"):
        raise ConfigError(f"--device must be auto, cpu or cuda, got {cfg.device!r}")
    paper_lambda(cfg.lam, 1, 1)


def default_tracking_uri() -> str:
    if os.environ.get("MLFLOW_TRACKING_URI"):
        return os.environ["MLFLOW_TRACKING_URI"]
    return f"sqlite:///{REPO_ROOT / 'results' / 'mlflow.db'}"


def cache_dir(cfg: RunConfig | None = None) -> Path:
    if cfg is not None and cfg.cache_dir:
        return Path(cfg.cache_dir)
    return Path(os.environ.get("VIEWBENCH_CACHE", REPO_ROOT / ".cache"))
