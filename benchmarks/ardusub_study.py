"""The ArduSub-on-a-BlueROV2 study: run notebooks/ardusub_bluerov2.ipynb, save it with its outputs.

    python benchmarks/ardusub_study.py [--out benchmarks/results/ardusub_study.json]
                                       [--notebook notebooks/ardusub_bluerov2.ipynb] [--no-save]
                                       [--duration S]

The notebook is the study (one source of truth: its settings, its calls of `sweeps.api`): the
BlueROV2 Heavy + Alpha 5 preset, the T200 curve (in the controller), the preset's thruster lag,
docs/examples/sensors_bluerov2.toml, the missions docs/examples/missions/bluerov2_station.toml
and bluerov2_waypoints.toml; ArduSub's Sub defaults against parameters tuned by `uvms tune`
on both missions, both checked by `uvms montecarlo`, and the exported `.params` file.

This script executes the notebook's code cells in order in one namespace, in the notebook's
directory (its results go under notebooks/runs/notebook-ardusub/, as when Jupyter runs it),
with matplotlib's Agg backend; each cell's printed output and its figures (`plt.show()`) are
saved as the cell's outputs, and the notebook is written back in place (nbformat 4; no
Jupyter needed). The results the notebook collects (`RESULTS`: held-out losses, Monte Carlo
figures, the tuned parameters, the .params text) are written to --out as JSON, with the
machine (os.cpu_count()) and the wall time of each cell. --duration S sets
UVMS_NOTEBOOK_DURATION (a short run; below 5 s the notebook's test settings); without it the
full settings run.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import io
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _rel(path) -> str:
    """A path as the results file records it: relative to the repository when inside it."""
    p = Path(path).resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(path)
NOTEBOOK = ROOT / "notebooks" / "ardusub_bluerov2.ipynb"


def _stream(text):
    return {"name": "stdout", "output_type": "stream", "text": text.splitlines(True)}


def execute(path: Path, save: bool):
    """Run the code cells; returns (namespace, [wall seconds per code cell])."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    nb = json.loads(path.read_text())
    ns = {"__name__": "__notebook__"}
    figures = []

    def show(*_, **__):
        for num in plt.get_fignums():
            buf = io.BytesIO()
            plt.figure(num).savefig(buf, format="png", dpi=plt.rcParams["figure.dpi"], bbox_inches="tight")
            figures.append(base64.b64encode(buf.getvalue()).decode())
        plt.close("all")
    plt.show = show
    walls, count = [], 0
    cwd = os.getcwd()
    os.chdir(path.parent)
    try:
        for cell in nb["cells"]:
            if cell["cell_type"] != "code":
                continue
            count += 1
            src = "".join(cell["source"])
            buf = io.StringIO()
            figures.clear()
            t0 = time.perf_counter()
            with contextlib.redirect_stdout(buf):
                exec(compile(src, f"{path.name}[cell {count}]", "exec"), ns)
            walls.append(time.perf_counter() - t0)
            print(buf.getvalue(), end="", file=sys.stderr)
            print(f"[cell {count}: {walls[-1]:.1f} s]", file=sys.stderr, flush=True)
            outputs = [_stream(buf.getvalue())] if buf.getvalue() else []
            outputs += [{"output_type": "display_data", "metadata": {},
                         "data": {"image/png": png, "text/plain": ["<Figure>"]}} for png in figures]
            cell["outputs"], cell["execution_count"] = outputs, count
    finally:
        os.chdir(cwd)
    if save:
        path.write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n")
    return ns, walls


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--notebook", type=Path, default=NOTEBOOK)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "ardusub_study.json")
    ap.add_argument("--no-save", action="store_true", help="do not write the outputs into the notebook")
    ap.add_argument("--duration", type=float, default=None, help="UVMS_NOTEBOOK_DURATION (default: unset, full run)")
    a = ap.parse_args()
    if a.duration is not None:
        os.environ["UVMS_NOTEBOOK_DURATION"] = str(a.duration)
    else:
        os.environ.pop("UVMS_NOTEBOOK_DURATION", None)
    t0 = time.perf_counter()
    ns, walls = execute(a.notebook.resolve(), not a.no_save)
    res = {"study": "ardusub_bluerov2", "notebook": _rel(a.notebook), "cpu_count": os.cpu_count(),
           "wall_s": time.perf_counter() - t0, "cell_wall_s": walls, **ns["RESULTS"]}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps({"study": "ardusub_bluerov2", "wall_s": round(res["wall_s"], 1), "held_out": res["held_out"]}))
    print(f"-> {a.out}")


if __name__ == "__main__":
    main()
