"""Headless pyrender rendering of views, in worker processes (one renderer each).

The backend (EGL, else OSMesa) is picked once per command by probing in a child
process, because PyOpenGL fixes its platform at import time. Workers are spawned, never
forked: a child forked after a GL context exists hangs.
"""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
from dataclasses import dataclass

import numpy as np

from bench import geometry
from bench.data import realism as knobs
from bench.data.realism import CAMERA_DISTANCE, Realism

SUPERSAMPLE = 2  # render at 2x and box-filter down: smoother edges at 32x32
# The key light shines from the upper left of the camera (azimuth -25°, elevation 30° in
# the camera's own frame) so that faces facing the viewer are shaded differently.
LIGHT_IN_CAMERA = geometry.rotation_from_angles(-25.0, 30.0)


@dataclass(frozen=True)
class RenderSettings:
    image_size: int
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    backend: str = "egl"
    realism: Realism = Realism()


def _prepare_gl(backend: str) -> None:
    os.environ["PYOPENGL_PLATFORM"] = backend
    os.environ.setdefault("LP_NUM_THREADS", "0")  # one llvmpipe thread per worker
    if not hasattr(np, "infty"):  # pyrender 0.1.45 still uses this NumPy 1 alias
        np.infty = np.inf


_PROBE = ("import os, sys; os.environ['PYOPENGL_PLATFORM']=sys.argv[1]; import numpy as np;"
          "np.infty=np.inf; import pyrender; pyrender.OffscreenRenderer(8, 8).delete()")


def pick_backend(requested: str = "auto") -> str:
    """'egl' or 'osmesa': the requested one, or the first that renders here."""
    requested = os.environ.get("VIEWBENCH_GL", requested)
    candidates = ["egl", "osmesa"] if requested == "auto" else [requested]
    for backend in candidates:
        probe = subprocess.run([sys.executable, "-c", _PROBE, backend], capture_output=True,
                               timeout=120)
        if probe.returncode == 0:
            return backend
    raise RuntimeError(f"no working OpenGL backend among {candidates}; install Mesa EGL or "
                       "OSMesa: apt-get install -y libegl1 libegl-mesa0 libosmesa6")


class Renderer:
    """One offscreen renderer; call :meth:`render` with a mesh and view angles."""

    def __init__(self, settings: RenderSettings):
        _prepare_gl(settings.backend)
        import pyrender

        self._pyrender = pyrender
        self.settings = settings
        side = settings.image_size * SUPERSAMPLE
        self._renderer = pyrender.OffscreenRenderer(side, side)
        self._camera = pyrender.PerspectiveCamera(yfov=2 * knobs.PLAIN_HALF_FOV, znear=0.1,
                                                  zfar=10.0)
        self._photos = knobs.load_photos(settings.realism) \
            if settings.realism.background == "photo" else ()

    def render(self, meshes, azimuths, elevations, scenes=None, material=None) -> np.ndarray:
        """Images (V, H, W, 3) uint8 of trimesh meshes seen from each (azimuth, elevation);
        ``scenes`` (realism.views_of) sets each view's light, camera and background, and
        ``material`` the (metallic, roughness) factors, where the spec's knobs vary them."""
        if scenes is not None:
            return self._render_scenes(self._scene(meshes, material), azimuths, elevations,
                                       scenes)
        pyrender = self._pyrender
        scene = pyrender.Scene(bg_color=[*self.settings.background, 1.0],
                               ambient_light=[0.45, 0.45, 0.45])
        for mesh in meshes:
            scene.add(pyrender.Mesh.from_trimesh(mesh, smooth=False))
        camera_node = scene.add(self._camera)
        light = pyrender.DirectionalLight(color=np.ones(3), intensity=2.5)
        light_node = scene.add(light)
        out = []
        for azimuth, elevation in zip(azimuths, elevations, strict=True):
            # The light comes from above the camera's left shoulder, fixed to the camera.
            pose, light_pose = _poses(azimuth, elevation, CAMERA_DISTANCE, LIGHT_IN_CAMERA)
            scene.set_pose(camera_node, pose)
            scene.set_pose(light_node, light_pose)
            colour, _ = self._renderer.render(scene)
            out.append(_downsample(colour[..., :3]))
        return np.stack(out)

    def _scene(self, meshes, material):
        pyrender = self._pyrender
        scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 0.0])
        for mesh in meshes:
            # pyrender drops a mesh's colours when it is handed a material, so the
            # factors are set on the materials it makes
            node = pyrender.Mesh.from_trimesh(mesh, smooth=False)
            for primitive in node.primitives if material is not None else ():
                primitive.material.metallicFactor, primitive.material.roughnessFactor = material
            scene.add(node)
        return scene

    def _render_scenes(self, scene, azimuths, elevations, scenes) -> np.ndarray:
        """The views of a scene whose light, camera and background vary per view: the
        object is rendered over a transparent background, moved by the principal-point
        shift and laid over that view's background."""
        pyrender = self._pyrender
        camera = pyrender.PerspectiveCamera(yfov=self._camera.yfov, znear=0.1, zfar=20.0)
        camera_node = scene.add(camera)
        light_node = scene.add(pyrender.DirectionalLight(color=np.ones(3), intensity=2.5))
        side = self.settings.image_size * SUPERSAMPLE
        out = []
        for view, (azimuth, elevation) in enumerate(zip(azimuths, elevations, strict=True)):
            pose, light_pose = _poses(
                azimuth, elevation, CAMERA_DISTANCE * scenes["distance"][view],
                geometry.rotation_from_angles(scenes["light_azimuth"][view],
                                              scenes["light_elevation"][view]))
            camera.yfov = 2 * knobs.half_fov(scenes["focal"][view])
            scene.set_pose(camera_node, pose)
            scene.set_pose(light_node, light_pose)
            light_node.light.intensity = float(scenes["light_intensity"][view])
            light_node.light.color = scenes["light_colour"][view]
            scene.ambient_light = np.full(3, scenes["ambient"][view])
            rgba, _ = self._renderer.render(scene, flags=pyrender.RenderFlags.RGBA)
            layer = _shifted(rgba.astype(np.float64) / 255, scenes["shift"][view])
            backdrop = knobs.background(self.settings.realism, side,
                                        int(scenes["background_seed"][view]),
                                        self.settings.background, self._photos)
            alpha = layer[..., 3:]
            # the renderer blends edges with its transparent black background, so its
            # colours are already weighted by coverage
            image = layer[..., :3] + (1 - alpha) * backdrop
            out.append(_downsample(np.round(255 * np.clip(image, 0, 1)).astype(np.uint8)))
        return np.stack(out)

    def close(self) -> None:
        self._renderer.delete()


def _poses(azimuth, elevation, distance, light_in_camera) -> tuple[np.ndarray, np.ndarray]:
    """The camera's pose looking at the origin from ``distance`` at (azimuth, elevation),
    and the pose of a light turned by ``light_in_camera`` in the camera's frame."""
    position = geometry.camera_position(azimuth, elevation)
    pose = np.eye(4)
    pose[:3, :3] = geometry.look_at_rotation(position)
    pose[:3, 3] = distance * position
    light_pose = pose.copy()
    light_pose[:3, :3] = pose[:3, :3] @ light_in_camera
    return pose, light_pose


def _shifted(layer: np.ndarray, shift) -> np.ndarray:
    """``layer`` moved by ``shift`` (x right, y up) half-images, what a principal point
    moved the other way gives; the uncovered border is transparent."""
    side = layer.shape[0]
    dx, dy = (int(round(s * side / 2)) for s in shift)
    out = np.zeros_like(layer)
    src_x, dst_x = slice(max(0, -dx), side - max(0, dx)), slice(max(0, dx), side - max(0, -dx))
    src_y, dst_y = slice(max(0, dy), side - max(0, -dy)), slice(max(0, -dy), side - max(0, dy))
    out[dst_y, dst_x] = layer[src_y, src_x]
    return out


def _downsample(image: np.ndarray) -> np.ndarray:
    h, w, c = image.shape
    blocks = image.reshape(h // SUPERSAMPLE, SUPERSAMPLE, w // SUPERSAMPLE, SUPERSAMPLE, c)
    return np.round(blocks.mean(axis=(1, 3))).astype(np.uint8)


# --- worker pool ------------------------------------------------------------------------

_WORKER: dict = {}


def _init_worker(settings: RenderSettings) -> None:
    """A pool worker's start. Only there is Ctrl-C ignored: it reaches the whole process
    group, the parent stops the pool, and a worker's own KeyboardInterrupt would only print
    its traceback; the main process must keep it (a render in-process is followed by
    training that Ctrl-C ends)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER["renderer"] = Renderer(settings)


def _render_task(task):
    from bench.data import sources

    index, source, azimuths, elevations, scenes, material_seed = task
    try:
        meshes = sources.load_meshes(source)
    except sources.UnreadableMesh as err:
        return index, None, str(err)
    renderer = _WORKER["renderer"]
    meshes, material = knobs.dress(meshes, renderer.settings.realism,
                                   np.random.default_rng(material_seed))
    return index, renderer.render(meshes, azimuths, elevations, scenes, material), None


def render_models(settings: RenderSettings, tasks, workers: int = 1, progress=None):
    """Render ``tasks`` = [(source, azimuths, elevations, scenes, material seed)], in order;
    ``scenes`` is None for a plain render (realism.views_of otherwise).

    Returns (images list with None for unreadable models, errors by task index).
    """
    jobs = [(i, *task) for i, task in enumerate(tasks)]
    images: list = [None] * len(jobs)
    errors: dict[int, str] = {}

    def collect(result):
        index, imgs, error = result
        images[index] = imgs
        if error:
            errors[index] = error
        if progress is not None:
            progress.update(1)

    if workers <= 1:
        _WORKER["renderer"] = Renderer(settings)
        try:
            for job in jobs:
                collect(_render_task(job))
        finally:
            _WORKER.pop("renderer").close()
    else:
        context = multiprocessing.get_context("spawn")
        with context.Pool(workers, initializer=_init_worker, initargs=(settings,)) as pool:
            for result in pool.imap_unordered(_render_task, jobs, chunksize=4):
                collect(result)
    return images, errors
