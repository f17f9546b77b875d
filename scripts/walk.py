"""How far a reader walks from the command line to a method's loss. The *path* is the
chain of project functions (bench/ and methods/) on the stack when `bench run` first calls
a method's ``losses``; a reader follows it, and steps into every project function a
function on the path calls on the way, then comes back. A *stop* is a distinct function
of the path or of those detours, its *files* are where the stops are, and *returns* are the
detours (the functions a reader comes back from).

    python scripts/walk.py [ROOT]             # ROOT: the checkout (default: this one)
    python scripts/walk.py --imports [ROOT]   # and the imports inside its functions

It runs `bench run --method regression --profile smoke` in this process, on a scratch
store and the usual cache, and prints one line: stops, files, returns."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path


def walk(root: Path) -> dict:
    sys.path.insert(0, str(root))
    folders = tuple(str(root / name) + os.sep for name in ("bench", "methods"))
    calls, reached = [], []  # (function, the id of its caller's frame, its own frame's id)

    def key(frame):
        return frame.f_code.co_filename, frame.f_code.co_name, frame.f_code.co_firstlineno

    def caller_in_project(frame):
        frame = frame.f_back
        while frame is not None and not frame.f_code.co_filename.startswith(folders):
            frame = frame.f_back
        return frame

    def tracer(frame, event, arg):
        if reached or event != "call" or not frame.f_code.co_filename.startswith(folders):
            return None
        caller = caller_in_project(frame)
        calls.append((key(frame), id(caller) if caller else None, id(frame)))
        if frame.f_code.co_name == "losses" and frame.f_code.co_filename.startswith(
                str(root / "methods")):
            path, here = [], frame
            while here is not None:
                if here.f_code.co_filename.startswith(folders):
                    path.append((key(here), id(here)))
                here = here.f_back
            reached.append(path[::-1])
        return None

    with tempfile.TemporaryDirectory() as store:
        os.environ["MLFLOW_TRACKING_URI"] = f"sqlite:///{store}/mlflow.db"
        from bench.cli import main

        sys.settrace(tracer)
        try:
            main(["run", "--method", "regression", "--profile", "smoke", "--quiet"])
        finally:
            sys.settrace(None)
    path = reached[0]
    on_path = {frame_id for _, frame_id in path}
    detours = list(dict.fromkeys(function for function, caller, own in calls
                                 if caller in on_path and own not in on_path))
    stops = list(dict.fromkeys([function for function, _ in path] + detours))
    return {"stops": len(stops), "files": len({function[0] for function in stops}),
            "returns": len(detours), "depth": len(path)}


def imports_in_functions(root: Path) -> tuple[int, int]:
    """Import statements inside functions of bench/ and methods/, and how many of them
    import bench or methods modules (lazy imports: a cycle or a slow import put off)."""
    import ast

    total = internal = 0
    for path in [*sorted((root / "bench").rglob("*.py")),
                 *sorted((root / "methods").rglob("*.py"))]:
        seen = set()
        for function in ast.walk(ast.parse(path.read_text())):
            if not isinstance(function, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            for node in ast.walk(function):
                if isinstance(node, ast.Import | ast.ImportFrom) and id(node) not in seen:
                    seen.add(id(node))
                    total += 1
                    name = (node.module if isinstance(node, ast.ImportFrom)
                            else node.names[0].name) or ""
                    internal += name.split(".")[0] in ("bench", "methods")
    return total, internal


if __name__ == "__main__":
    arguments = [a for a in sys.argv[1:] if a != "--imports"]
    root = Path(arguments[0] if arguments else Path(__file__).resolve().parents[1]).resolve()
    if "--imports" in sys.argv:
        total, internal = imports_in_functions(root)
        print(f"{total} imports inside functions, {internal} of them of bench or methods "
              "modules")
    else:
        found = walk(root)
        print(f"{found['stops']} stops in {found['files']} files, {found['returns']} "
              f"returns (the loss is {found['depth']} calls deep)")
