"""Novel view synthesis: encode one image, decode it every 30° of azimuth."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from bench import geometry
from bench.errors import ConfigError
from bench.run.sampling import as_float

SYNTH_ELEVATION = 20.0
SYNTH_AZIMUTHS = np.arange(0.0, 360.0, 30.0)


def novel_view_rows(method, viewset, models: int = 4):
    """Rows [source image, 12 decoded views] for the first test models, or None."""
    if not method.has_decoder:
        return None
    positions = geometry.camera_position(SYNTH_AZIMUTHS, np.full(len(SYNTH_AZIMUTHS),
                                                                 SYNTH_ELEVATION))
    rows = []
    for source in as_float(viewset.images[:models, 0]):
        sources = np.repeat(source[None], len(positions), axis=0)
        rows.append([source, *method.decode(sources, positions.astype(np.float32))])
    return rows


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")  # what the novel-view grid can be saved as


def synth_from_run(run_id: str, tracking_uri: str, out_path: str) -> str:
    """Rebuild a finished run's model from its artifacts and write its novel-view grid."""
    from bench import tracking
    from bench.config import RunConfig
    from bench.run import loop, mlflow_run, plots

    if Path(out_path).suffix.lower() not in IMAGE_SUFFIXES or Path(out_path).is_dir():
        raise ConfigError(f"--out must be an image file ({', '.join(IMAGE_SUFFIXES)}), got "
                          f"{out_path}")
    if not Path(out_path).parent.is_dir():
        raise ConfigError(f"--out {out_path}: folder {Path(out_path).parent} does not exist")
    store = tracking.reading_client(tracking_uri)
    try:
        store.get_run(run_id)
    except Exception:
        raise ConfigError(f"no run {run_id!r} in {tracking_uri}") from None
    with tempfile.TemporaryDirectory() as tmp:
        try:
            config_file = store.download_artifacts(run_id, "config.json", tmp)
            state_file = store.download_artifacts(run_id, tracking.STATE_FILE, tmp)
        except Exception:
            raise ConfigError(f"run {run_id} has no config.json/{tracking.STATE_FILE} "
                              "artifacts (runs logged before model state was saved as arrays "
                              "cannot be rebuilt)") from None
        cfg = RunConfig.from_dict(json.loads(Path(config_file).read_text()))
        try:
            state = mlflow_run.load_state(state_file)
        except ValueError as err:
            raise ConfigError(f"run {run_id}: {tracking.STATE_FILE} is not a plain array "
                              f"file, refused ({err})") from None
    prepared = loop.prepare(cfg, render_quiet=True)
    method = prepared.build_method()
    expected = method.state()
    misfit = next((k for k in sorted(expected) if k not in state
                   or np.shape(state[k]) != np.shape(expected[k])), None)
    if misfit is not None or set(state) != set(expected):
        raise ConfigError(f"run {run_id}: {tracking.STATE_FILE} does not fit the network its "
                          f"config.json describes (first misfit: "
                          f"{misfit or sorted(set(state) - set(expected))[0]})")
    method.load_state(state)
    rows = novel_view_rows(method, prepared.splits.test)
    if rows is None:
        raise ConfigError(f"method {cfg.method} has no decoder; novel views need 'ours'")
    plots.image_grid(rows, out_path)
    return out_path
