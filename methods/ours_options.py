"""The paper method's own settings, shared by `ours` (PyTorch) and `ours_jax`, and λ.

λ weighs the paper's two loss terms, which are sums over whole sets:
Σ_T ‖f_v(I) − v‖² + λ Σ_{T∪U} recon. The methods compute per-batch *means*, so they apply
the equivalent weight w = λ(|T|+|U|)/|T| to the mean reconstruction loss.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from bench.sdk import ConfigError, check_ranges

RECON_LOSSES = ("l2", "perceptual", "ssim")
MAX_POINTS = 4096  # k far beyond the paper's 256: the embedding and decoder grow with it


@dataclass(frozen=True)
class OursOptions:
    lam: str = field(default="auto", metadata={
        "help": "the paper's λ: 'auto' (labelled/unlabelled ratio), 'F*auto' or a number "
                "(also --lam)"})
    points: int = field(default=64, metadata={
        "help": "k, number of 3D points in the embedding f_e(I) (per profile: smoke 8, "
                "default 64, paper 256)",
        "profiles": {"smoke": 8, "default": 64, "paper": 256}})
    recon_loss: str = field(default="l2", metadata={
        "help": "reconstruction loss: l2 | ssim | perceptual (VGG16 relu2_2, PyTorch only)"})
    vgg_weights: str = field(default="", metadata={
        "help": "path to torchvision's VGG16 weights for the perceptual loss"})
    colour_offset: bool = field(default=True, metadata={
        "help": "f_d adds an image-wide colour offset to its output (false: f_d as it was "
                "before issue 14, an ablation)"})

    def __post_init__(self):
        paper_lambda(self.lam, 1, 1)
        check_ranges(self, {
            "points": (lambda v: 1 <= v <= MAX_POINTS, f"in [1, {MAX_POINTS}]"),
            "recon_loss": (lambda v: v in RECON_LOSSES, f"one of {', '.join(RECON_LOSSES)}")})


def paper_lambda(lam: str, labelled: int, unlabelled: int) -> float:
    """λ itself. 'auto' is the paper's choice, labelled / unlabelled images, so that summed
    over the sets both terms weigh the same. With no unlabelled images (100% labels) the
    pair set is the labelled set and equal weight means λ = 1. ``"3*auto"`` scales it."""
    lam = str(lam)
    scale, _, rest = lam.rpartition("*") if "*" in lam else ("1", "", lam)
    try:
        factor = float(scale)
        value = (1.0 if unlabelled == 0 else labelled / unlabelled) if rest == "auto" \
            else float(rest)
    except ValueError:
        raise ConfigError(f"lam must be 'auto', 'F*auto' or a number, got {lam!r}") from None
    value *= factor
    if not 0 <= value < float("inf"):
        raise ConfigError(f"lam must be a finite number >= 0, got {lam!r}")
    return value


def recon_weight(lam: str, labelled: int, unlabelled: int) -> float:
    """The weight w on the per-batch *mean* reconstruction loss that reproduces the paper.

    Σ_T sup + λ Σ_{T∪U} rec = |T|·mean(sup) + λ(|T|+|U|)·mean(rec); divided by |T| this is
    mean(sup) + w·mean(rec) with w = λ(|T|+|U|)/|T|. For 'auto', w = (|T|+|U|)/|U|: about 1
    at 1-10% labels and 1 at 100%. Without labels (|T| = 0) only the reconstruction term
    is left and w = 1.
    """
    value = paper_lambda(lam, labelled, unlabelled)
    if labelled == 0:
        return 1.0
    return value * (labelled + unlabelled) / labelled
