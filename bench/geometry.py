"""Viewpoint geometry and the harness metric.

Convention, used everywhere (renderer, methods, metric, reports):

* azimuth ``a`` and elevation ``e`` in degrees; the camera sits on the unit sphere at
  ``p = (cos e sin a, cos e cos a, sin e)`` in object coordinates, +z is up.
* the look-at rotation ``R = [x y z]`` (columns) is the camera-to-object rotation of an
  OpenGL camera at ``p`` looking at the origin: ``z = p``, ``x = up × z / |up × z|``
  (at the poles, where that vanishes, the limit from the camera's azimuth), ``y = z × x``.
  An in-plane angle ``t`` turns the camera about its own z axis: ``R @ Rz(t)``.
* the error between two rotations is the geodesic angle
  ``θ = arccos(clip((tr(R1ᵀ R2) − 1) / 2, −1, 1))`` in degrees, over the full [0°, 180°].

The numpy functions are the reference; ``torch_*`` and ``jax_*`` twins are differentiable
and imported lazily so that a torch run never imports JAX and the other way round.
"""

from __future__ import annotations

import numpy as np

ACC_THRESHOLD_DEG = 30.0
FLIP_THRESHOLD_DEG = 150.0  # errors above this are front/back confusions (paper §4.4)
# Keeps the normalisations finite and differentiable when a prediction is near zero or
# straight above the object (where up × z vanishes).
EPS = 1e-7


def camera_position(azimuth_deg, elevation_deg) -> np.ndarray:
    """Unit camera position(s) ``(..., 3)`` from azimuth and elevation in degrees."""
    a = np.deg2rad(np.asarray(azimuth_deg, dtype=np.float64))
    e = np.deg2rad(np.asarray(elevation_deg, dtype=np.float64))
    return np.stack([np.cos(e) * np.sin(a), np.cos(e) * np.cos(a), np.sin(e)], axis=-1)


def angles_from_position(position) -> tuple[np.ndarray, np.ndarray]:
    """(azimuth in [0, 360), elevation in [-90, 90]) in degrees of camera position(s)."""
    p = np.asarray(position, dtype=np.float64)
    p = p / np.maximum(np.linalg.norm(p, axis=-1, keepdims=True), EPS)
    azimuth = np.rad2deg(np.arctan2(p[..., 0], p[..., 1])) % 360.0
    elevation = np.rad2deg(np.arcsin(np.clip(p[..., 2], -1.0, 1.0)))
    return azimuth, elevation


def _rot_z(inplane_deg) -> np.ndarray:
    t = np.deg2rad(np.asarray(inplane_deg, dtype=np.float64))
    c, s = np.cos(t), np.sin(t)
    zero, one = np.zeros_like(t), np.ones_like(t)
    return np.stack(
        [np.stack([c, -s, zero], -1), np.stack([s, c, zero], -1), np.stack([zero, zero, one], -1)],
        -2,
    )


def look_at_rotation(position, inplane_deg=None) -> np.ndarray:
    """Camera-to-object rotation(s) ``(..., 3, 3)`` for camera position(s) ``(..., 3)``."""
    p = np.asarray(position, dtype=np.float64)
    z = p / np.maximum(np.linalg.norm(p, axis=-1, keepdims=True), EPS)
    # x from the camera's azimuth instead of normalising up × z: the same wherever up × z
    # is non-zero, and still a frame straight above or below the object, where it vanishes
    # (there the azimuth, atan2 of the tiny horizontal part, says which way the camera rolls)
    azimuth = np.arctan2(z[..., 0], z[..., 1])
    x = np.stack([-np.cos(azimuth), np.sin(azimuth), np.zeros_like(azimuth)], axis=-1)
    y = np.cross(z, x)
    rotation = np.stack([x, y, z], axis=-1)
    if inplane_deg is not None:
        rotation = rotation @ _rot_z(np.broadcast_to(inplane_deg, z.shape[:-1]))
    return rotation


def rotation_from_angles(azimuth_deg, elevation_deg, inplane_deg=0.0) -> np.ndarray:
    return look_at_rotation(camera_position(azimuth_deg, elevation_deg), inplane_deg)


def geodesic_error_deg(rotation_a, rotation_b) -> np.ndarray:
    """Geodesic angle in degrees between rotations, in [0, 180].

    Through the trace, not ``asin(|sin θ|)`` (which folds 170° onto 10°) and not a
    spectral norm of the difference (which reports θ/√2).
    """
    ra, rb = np.asarray(rotation_a, np.float64), np.asarray(rotation_b, np.float64)
    trace = np.einsum("...ji,...ji->...", ra, rb)  # tr(Raᵀ Rb)
    return np.rad2deg(np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0)))


def viewpoint_error_deg(true_position, predicted_position, true_inplane_deg=None,
                        predicted_inplane_deg=None) -> np.ndarray:
    """Geodesic error between the look-at rotations of true and predicted cameras."""
    return geodesic_error_deg(
        look_at_rotation(true_position, true_inplane_deg),
        look_at_rotation(predicted_position, predicted_inplane_deg),
    )


def summarize(errors_deg) -> dict[str, float]:
    """The harness metric: Acc@30 (share with θ ≤ 30°, in percent) and MedErr (degrees)."""
    errors = np.asarray(errors_deg, dtype=np.float64).ravel()
    if errors.size == 0:
        raise ValueError("no errors to summarise")
    return {
        "n": int(errors.size),
        "acc30": float(100.0 * np.mean(errors <= ACC_THRESHOLD_DEG)),
        "mederr": float(np.median(errors)),
    }


def flip_summary(true_position, predicted_position, errors_deg=None) -> dict[str, float]:
    """How much of the error is front/back symmetry: the share (%) of errors above
    FLIP_THRESHOLD_DEG, and Acc@30 when a prediction may match the truth or the truth
    turned 180° in azimuth (about the vertical z axis), i.e. with flips forgiven.
    ``errors_deg``: the plain errors when the caller has them already."""
    truth = np.asarray(true_position, np.float64)
    errors = (viewpoint_error_deg(truth, predicted_position) if errors_deg is None
              else np.asarray(errors_deg, np.float64))
    return {"flip_share": float(100.0 * np.mean(errors > FLIP_THRESHOLD_DEG)),
            "acc30_folded": _acc30_forgiving(errors, truth * HALF_TURN, predicted_position)}


SURE_SHARES = (25, 50, 75)  # percent of test images a selective-prediction table keeps


def selective_summary(errors_deg, uncertainty) -> dict[str, float]:
    """How well a method's own uncertainty ranks its errors: Acc@30 and MedErr of the
    SURE_SHARES percent of images it is surest of, and the AUROC of the uncertainty for
    telling errors above ACC_THRESHOLD_DEG from the rest (0.5: no better than chance),
    from the Mann-Whitney U statistic (ties count half)."""
    from scipy.stats import mannwhitneyu

    errors = np.asarray(errors_deg, np.float64).ravel()
    uncertainty = np.asarray(uncertainty, np.float64).ravel()
    surest = errors[np.argsort(uncertainty, kind="stable")]
    out = {}
    for share in SURE_SHARES:
        kept = summarize(surest[: max(1, round(len(errors) * share / 100))])
        out[f"acc30_surest{share}"], out[f"mederr_surest{share}"] = kept["acc30"], kept["mederr"]
    wrong = errors > ACC_THRESHOLD_DEG
    out["uncertainty_auroc"] = (
        float(mannwhitneyu(uncertainty[wrong], uncertainty[~wrong]).statistic
              / (wrong.sum() * (~wrong).sum())) if 0 < wrong.sum() < len(errors) else np.nan)
    return out


# Sign changes of a camera position (x, y, z): a half turn about the vertical axis
# (a → a + 180°), and the mirror images in the two vertical planes through the object's
# centre: the one holding the 90° and 270° cameras (y negated, a → 180° − a) and the one
# holding the 0° and 180° cameras (x negated, a → −a).
HALF_TURN = np.array([-1.0, -1.0, 1.0])
MIRRORS = {"acc30_mirror_y": np.array([1.0, -1.0, 1.0]),
           "acc30_mirror_x": np.array([-1.0, 1.0, 1.0])}


def _acc30_forgiving(errors, other_truth, predicted_position) -> float:
    """Acc@30 (%) when a prediction may match the truth (``errors``) or ``other_truth``."""
    forgiven = np.minimum(errors, viewpoint_error_deg(other_truth, predicted_position))
    return float(100.0 * np.mean(forgiven <= ACC_THRESHOLD_DEG))


def mirror_summary(true_azimuth, true_elevation, predicted_azimuth,
                   predicted_elevation) -> dict[str, float]:
    """Acc@30 (%) with a prediction allowed to match the truth's mirror image in either
    vertical plane of MIRRORS, one plane at a time. A model that learnt the viewpoints of
    a few labelled models can fold one half of the azimuth circle onto the other (the 1%
    scatters show a → 180° − a); the points these add to Acc@30 say how much of the
    error that fold is."""
    truth = camera_position(true_azimuth, true_elevation)
    predicted = camera_position(predicted_azimuth, predicted_elevation)
    errors = viewpoint_error_deg(truth, predicted)
    return {name: _acc30_forgiving(errors, truth * signs, predicted)
            for name, signs in MIRRORS.items()}


def azimuth_error(true_azimuth, predicted_azimuth) -> np.ndarray:
    """Absolute azimuth error in degrees, the short way round the circle (350° against
    10° is 20°, not 340°)."""
    error = np.abs(np.asarray(predicted_azimuth, np.float64)
                   - np.asarray(true_azimuth, np.float64)) % 360.0
    return np.minimum(error, 360.0 - error)


def angle_summary(true_azimuth, true_elevation, predicted_azimuth,
                  predicted_elevation) -> dict[str, float]:
    """Which angle is wrong: the median absolute azimuth error (the short way round the
    circle, so 350° against 10° is 20°, not 340°), the median absolute elevation error,
    and the share (%) of azimuth errors of 60-120°, a side view taken for a front or back
    one or the other way round. Azimuth means little near the poles, where it is
    undefined; the harness's datasets keep elevation well away from them."""
    azimuth = azimuth_error(true_azimuth, predicted_azimuth)
    elevation = np.abs(np.asarray(predicted_elevation, np.float64)
                       - np.asarray(true_elevation, np.float64))
    return {"azimuth_mederr": float(np.median(azimuth)),
            "elevation_mederr": float(np.median(elevation)),
            "quarter_share": float(100.0 * np.mean((azimuth >= 60.0) & (azimuth <= 120.0)))}


def align_rotation(predicted_position, true_position) -> np.ndarray:
    """Best rotation mapping predicted camera directions onto true ones (unsupervised mode)."""
    from scipy.spatial.transform import Rotation

    pred = np.asarray(predicted_position, np.float64)
    pred = pred / np.maximum(np.linalg.norm(pred, axis=-1, keepdims=True), EPS)
    rotation, _ = Rotation.align_vectors(np.asarray(true_position, np.float64), pred)
    return rotation.as_matrix()


# --- torch twin -------------------------------------------------------------------------

def torch_look_at_rotation(position):
    """Differentiable torch version of :func:`look_at_rotation` (no in-plane angle)."""
    import torch

    z = position / position.norm(dim=-1, keepdim=True).clamp_min(EPS)
    up = torch.zeros_like(z)
    up[..., 2] = 1.0
    x = torch.linalg.cross(up, z, dim=-1)
    x = x / x.norm(dim=-1, keepdim=True).clamp_min(EPS)
    y = torch.linalg.cross(z, x, dim=-1)
    return torch.stack([x, y, z], dim=-1)


def torch_geodesic_error_deg(rotation_a, rotation_b):
    import torch

    trace = torch.einsum("...ji,...ji->...", rotation_a, rotation_b)
    return torch.rad2deg(torch.arccos(torch.clamp((trace - 1.0) / 2.0, -1.0, 1.0)))


# --- JAX twin ---------------------------------------------------------------------------

def jax_look_at_rotation(position):
    """Differentiable JAX version of :func:`look_at_rotation` (no in-plane angle)."""
    import jax.numpy as jnp

    z = position / jnp.maximum(jnp.linalg.norm(position, axis=-1, keepdims=True), EPS)
    up = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0], dtype=z.dtype), z.shape)
    x = jnp.cross(up, z)
    x = x / jnp.maximum(jnp.linalg.norm(x, axis=-1, keepdims=True), EPS)
    y = jnp.cross(z, x)
    return jnp.stack([x, y, z], axis=-1)


def jax_geodesic_error_deg(rotation_a, rotation_b):
    import jax.numpy as jnp

    trace = jnp.einsum("...ji,...ji->...", rotation_a, rotation_b)
    return jnp.rad2deg(jnp.arccos(jnp.clip((trace - 1.0) / 2.0, -1.0, 1.0)))
