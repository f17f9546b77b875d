"""Issue #48's cases, run as the issue ran them: each from an empty folder with a fresh
store and an empty cache, `bench ... --profile smoke --threads 1`. Prints one JSON line per
case: exit code, seconds, stderr lines, the last stderr line, and the files the case left
in its folder beyond its inputs. A one-off probe (reports/archive/bad_input_48.md); run it as
`.venv/bin/python reports/probes/rerun_48.py [NAME-PART ...]`.
"""

import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = str(HERE.parents[1])
RUN = ["run", "--method", "regression", "--profile", "smoke", "--threads", "1"]
SPEC = 'name = "user"\ncategories = ["car"]\nmodels_per_category = 10\n'


def files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def case(name, argv, env=None, setup=None, timeout=150) -> None:
    folder = Path(tempfile.mkdtemp(prefix="f48-"))
    environment = {**os.environ, "PYTHONPATH": REPO,
                   "MLFLOW_TRACKING_URI": f"sqlite:///{folder}/store/mlflow.db",
                   "VIEWBENCH_CACHE": str(folder / "cache")}
    if setup:
        setup(folder)
    environment.update({k: v.replace("{d}", str(folder)) for k, v in (env or {}).items()})
    before, started = files(folder), time.time()
    process = subprocess.Popen([sys.executable, "-m", "bench.cli",
                                *[a.replace("{d}", str(folder)) for a in argv]],
                               cwd=folder, env=environment, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _, err = process.communicate(timeout=timeout)
        code = process.returncode
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        _, err = process.communicate()
        code = "HANG"
    lines = [line for line in err.strip().splitlines() if line.strip()]
    print(json.dumps({"case": name, "rc": code, "s": round(time.time() - started, 1),
                      "lines": len(lines), "last": lines[-1][:160] if lines else "",
                      "new": [f for f in files(folder) if f not in before][:6]}), flush=True)
    shutil.rmtree(folder, ignore_errors=True)


def writes(relative: str, text: str, encoding: str = "utf-8"):
    def setup(folder: Path) -> None:
        (folder / relative).parent.mkdir(parents=True, exist_ok=True)
        (folder / relative).write_text(text, encoding=encoding)
    return setup


def other_application(folder: Path) -> None:
    with sqlite3.connect(folder / "app.db") as db:
        db.execute("create table people (name text)")
        db.execute("insert into people values ('x')")


def method(name: str, option: str) -> list[str]:
    return ["run", "--method", name, "--profile", "smoke", "--threads", "1", "--set", option]


CASES = [
    ("app.db run", RUN, {"MLFLOW_TRACKING_URI": "sqlite:///app.db"}, other_application),
    ("sqlite://// run", RUN, {"MLFLOW_TRACKING_URI": "sqlite:////"}, None),
    ("sqlite:/// run", RUN, {"MLFLOW_TRACKING_URI": "sqlite:///"}, None),
    ("relative sqlite run (valid)", RUN, {"MLFLOW_TRACKING_URI": "sqlite:///mlflow.db"}, None),
    ("text store run", RUN, None, writes("store/mlflow.db", "hello\n")),
    ("text store sweep", ["sweep", "smoke", "--seeds", "1", "--threads", "1"], None,
     writes("store/mlflow.db", "hello\n")),
    ("file: uri run", RUN, {"MLFLOW_TRACKING_URI": "file:///{d}/mlruns"}, None),
    ("postgres run", RUN, {"MLFLOW_TRACKING_URI": "postgresql://u@127.0.0.1:1/db"}, None),
    ("databricks run", RUN, {"MLFLOW_TRACKING_URI": "databricks"}, None),
    ("cache regular file", RUN, {"VIEWBENCH_CACHE": "{d}/afile"}, writes("afile", "x")),
    ("cache /dev/null", RUN, {"VIEWBENCH_CACHE": "/dev/null"}, None),
    ("server timeout abc", RUN, {"VIEWBENCH_SERVER_TIMEOUT": "abc"}, None),
    ("ui port 70000", ["ui", "--port", "70000"], None, None),
    ("utf16 spec", RUN + ["--dataset", "{d}/s.toml"], None, writes("s.toml", SPEC, "utf-16")),
    ("azimuth 1e308", RUN + ["--dataset", "{d}/s.toml"], None,
     writes("s.toml", SPEC + "azimuth = [-1e308, 1e308]\n")),
    ("models 1e12", RUN + ["--dataset", "{d}/s.toml"], None,
     writes("s.toml", SPEC.replace("10", "1000000000000"))),
    ("width 2^40", RUN + ["--width", "1099511627776"], None, None),
    ("threads 2^64 in a config", ["run", "--method", "regression", "--profile", "smoke",
                                  "--config", "{d}/c.toml"], None,
     writes("c.toml", "threads = 18446744073709551616\n")),
    ("ours points 1e12", method("ours", "points=1000000000000"), None, None),
    ("mean_teacher scale 50", method("mean_teacher", "scale=50"), None, None),
    ("mean_teacher ema 5", method("mean_teacher", "ema=5"), None, None),
    ("mean_teacher noise 1e308", method("mean_teacher", "noise=1e308"), None, None),
    ("score duplicated header", ["score", "{d}/p.csv"], None, writes(
        "p.csv", "gt_azimuth,gt_elevation,pred_azimuth,pred_elevation,gt_azimuth\n"
                 "10,10,10,10,190\n")),
    ("score /dev/zero", ["score", "/dev/zero"], None, None),
    ("report --out /", ["report", "smoke", "--out", "/"], None, None),
    ("report --out a file", ["report", "smoke", "--out", "{d}/afile"], None,
     writes("afile", "x")),
]
SERVERS = (("hang", 18761), ("drip", 18762), ("bytes", 18763), ("nonjson", 18764))


def main(only: list[str]) -> None:
    for name, argv, env, setup in CASES:
        if not only or any(part in name for part in only):
            case(name, argv, env, setup)
    for kind, port in SERVERS:
        if only and not any(part in f"server {kind}" for part in only):
            continue
        server = subprocess.Popen([sys.executable, str(HERE / "servers_48.py"), kind,
                                   str(port)])
        time.sleep(1)
        env = {"MLFLOW_TRACKING_URI": f"http://127.0.0.1:{port}",
               "VIEWBENCH_SERVER_TIMEOUT": "2"}
        case(f"server {kind} run", RUN, env)
        case(f"server {kind} report", ["report", "smoke"], env)
        server.kill()


if __name__ == "__main__":
    main(sys.argv[1:])
