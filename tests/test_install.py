"""`pip install .` gives a `bench` that works from any folder."""

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from bench.errors import missing_extra
from tests.helpers import REPO


def test_a_missing_optional_dependency_names_its_extra():
    message = str(missing_extra(ModuleNotFoundError(name="flax.nnx"), "method ours_jax"))
    assert message == ("method ours_jax needs flax, which is not installed: pip install "
                       "'viewbench[jax]'")
    assert "viewbench[ray]" in str(missing_extra(ModuleNotFoundError(name="ray"), "x"))


@pytest.mark.slow
def test_the_wheel_installs_and_runs_from_another_folder(tmp_path):
    # Build from a copy of the sources: setuptools leaves build/ in the folder it builds.
    source = tmp_path / "source"
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(
        ".git", ".venv", ".cache", "results", "build", "*.egg-info", "__pycache__"))
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(wheels), str(source)], check=True, capture_output=True)
    (wheel,) = wheels.glob("viewbench-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    python = venv / "bin" / "python"
    # The dependencies come from this environment (no download); viewbench from the wheel.
    site = subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_paths()"
                           "['purelib'])"], capture_output=True, text=True).stdout.strip()
    Path(site, "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([python, "-m", "pip", "install", "-q", "--no-deps", str(wheel)], check=True,
                   capture_output=True)
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items()
           if k not in ("MLFLOW_TRACKING_URI", "VIEWBENCH_CACHE", "PYTHONPATH")}
    bench = str(venv / "bin" / "bench")
    out = subprocess.run([bench, "ls"], cwd=work, env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "ours_jax" in out.stdout and "smoke" in out.stdout
    where = subprocess.run([python, "-c", "import bench; print(bench.__file__)"], cwd=work,
                           env=env, capture_output=True, text=True).stdout
    assert str(venv) in where  # the installed copy, not the checkout
    out = subprocess.run([bench, "run", "--method", "regression", "--profile", "smoke",
                          "--quiet"], cwd=work, env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert (work / ".cache").is_dir() and (work / "results" / "mlflow.db").is_file()
