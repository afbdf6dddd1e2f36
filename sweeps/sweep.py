"""`uvms sweep DESIGN.toml --out DIR`: gain sets x seeds of a scenario from a design.

Writes results.csv (one row per gain set, appended and fsync'ed after every chunk),
manifest.json (command, resolved design, seeds, versions, device, timings, chunk) and a
figure: a heat map of loss_mean over the first two swept parameters (grid designs with
>= 2 parameters; the min over any further parameters), else loss_mean against the first.

Resume: when DIR already holds results.csv and a manifest whose resolved design equals
this one, the complete rows already written are kept and the sweep continues after them
(a partly written last line is dropped). A different design in DIR is an error.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from .cli import UsageError, resolve_model
from .design import parse

DEFAULT_CHUNK = 256


def _fmt(v):
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))


def _complete_rows(path: Path, header: list) -> int:
    """The number of complete data rows of results.csv; truncates a partial tail."""
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if end == 0:
        raise UsageError(f"{path}: no header line; remove the file or use a new --out")
    lines = data[:end].decode().splitlines()
    if lines[0].split(",") != header:
        raise UsageError(f"{path}: columns differ from this design's; use a new --out directory")
    if end != len(data):
        with open(path, "r+b") as f:
            f.truncate(end)
            f.flush()
            os.fsync(f.fileno())
    return len(lines) - 1


def _resolved(design, args, model, dtype, seeds, duration, current_model):
    r = design.resolved()
    r.update({"seeds": seeds, "duration": duration, "model": model.name, "dtype": dtype,
              "current_model": current_model,
              "disturbance_seeds": list(range(design.seed, design.seed + seeds))})
    return r


def run(args) -> int:
    import jax
    import jax.numpy as jnp
    from uvms_jax import scenarios
    from . import batch
    from .mission import build
    from .output import device, versions, write_json
    t_start = time.perf_counter()
    quiet = args.quiet
    design = parse(args.design)
    if args.chunk is not None and args.chunk < 1:
        raise UsageError(f"--chunk must be >= 1, got {args.chunk}")
    if args.seeds is not None and args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration must be a positive number, got {args.duration}")
    if not args.out:
        raise UsageError("sweep needs --out DIR")
    seeds = args.seeds or design.seeds
    dtype = jnp.float64 if args.x64 else jnp.float32
    model = resolve_model(args)
    mission = build(model, design.scenario, design.controller, None, args.duration, dtype, args.current_model)
    N = design.table.shape[0]
    chunk = min(args.chunk or DEFAULT_CHUNK, N)
    resolved = _resolved(design, args, model, jnp.dtype(dtype).name, seeds,
                         float(mission.scenario.duration), scenarios.current_model_of(mission.scenario))
    header = design.columns + batch.stat_columns(design.controller)

    out = Path(args.out)
    if jax.process_count() > 1 and jax.process_index() > 0:
        # several hosts: every process computes every row (fetch gathers them); process 0
        # owns --out, the others keep the same files in a scratch folder below it
        out = out / f".process-{jax.process_index()}"
    results, man_path = out / "results.csv", out / "manifest.json"
    done = 0
    if results.exists():
        try:
            old = json.loads(man_path.read_text())
        except (FileNotFoundError, json.JSONDecodeError):
            raise UsageError(f"{out}: results.csv without a readable manifest.json; use a new --out directory") from None
        if old.get("design") != json.loads(json.dumps(resolved)):
            raise UsageError(f"{out} holds a sweep of a different design; use a new --out directory")
        done = _complete_rows(results, header)
        if done > N:
            raise UsageError(f"{results}: more rows than the design has; use a new --out directory")
    out.mkdir(parents=True, exist_ok=True)
    manifest = {"command": " ".join(["uvms"] + sys.argv[1:]),
                "design": resolved, "design_file": str(args.design), "seeds": seeds,
                "chunk": chunk, "versions": versions(), "device": device(),
                "devices": jax.device_count(), "resumed_from_row": done,
                "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    write_json(man_path, manifest)
    if not results.exists():
        with open(results, "w") as f:
            f.write(",".join(header) + "\n")
            f.flush()
            os.fsync(f.fileno())

    K = math.ceil((N - done) / chunk)
    say = (lambda s: None) if quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    if not quiet:
        say(f"uvms sweep: {N} gain sets x {seeds} seeds of {design.scenario}/{design.controller}, "
            f"chunk {chunk}, {jax.device_count()} device(s)" + (f"; resuming after row {done}" if done else ""))
    throttle = float(os.environ.get("UVMS_SWEEP_THROTTLE_S", "0") or 0)   # test hook: slow chunks
    t_first = None
    t0 = time.perf_counter()
    missions_done = 0
    with open(results, "a") as f:
        from uvms_jax.scenarios import DisturbanceSpec
        spec = DisturbanceSpec(**design.disturbance) if design.disturbance else None
        for i, (lo, rows) in enumerate(batch.evaluate(mission, design.table, design.columns, seeds,
                                                      chunk, spec=spec, seed0=design.seed, start=done)):
            buf = io.StringIO()
            for r in rows:
                buf.write(",".join(_fmt(r[c]) for c in header) + "\n")
            f.write(buf.getvalue())
            f.flush()
            os.fsync(f.fileno())
            now = time.perf_counter()
            if t_first is None:
                t_first = now - t0
            missions_done += len(rows) * seeds
            if i == 0:     # the first chunk includes compilation: rate of the rest after it
                t1, m1 = now, missions_done
            rate = (missions_done - m1) / (now - t1) if i else missions_done / max(now - t0, 1e-9)
            left = (N - lo - len(rows)) * seeds
            say(f"  chunk {i + 1}/{K}  rows {lo + len(rows)}/{N}  {rate:.1f} missions/s  ETA {left / max(rate, 1e-9):.0f} s")
            if throttle:
                time.sleep(throttle)
    t_run = time.perf_counter() - t0
    fig = figure(out, design)
    extra = figures_extra(out, design)
    manifest["timings"] = {"first_chunk_s": t_first, "run_s": t_run,
                           "total_s": time.perf_counter() - t_start}
    manifest["figure"] = fig
    manifest["figures"] = [fig] + extra
    manifest["complete"] = True
    write_json(man_path, manifest)
    if not quiet:
        best = read_results(results)
        if best["loss_mean"].size and np.isfinite(best["loss_mean"]).any():
            b = int(np.nanargmin(best["loss_mean"]))
            sets = ", ".join(f"{c} = {best[c][b]:.4g}" for c in design.columns)
            print(f"best loss_mean {best['loss_mean'][b]:.4g} at {sets}")
        print(f"{N} sets x {seeds} seeds in {t_run:.1f} s -> {results}")
    return 0


def read_results(path) -> dict:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    cols = rows[0]
    data = np.array([[float(x) for x in r] for r in rows[1:]], float).reshape(-1, len(cols))
    return {c: data[:, j] for j, c in enumerate(cols)}


def _edges(v, log):
    v = np.asarray(v, float)
    if v.size == 1:
        return (np.array([v[0] / 1.5, v[0] * 1.5]) if log else np.array([v[0] - 0.5, v[0] + 0.5]))
    w = np.log(v) if log else v
    mid = (w[1:] + w[:-1]) / 2
    e = np.concatenate([[w[0] - (mid[0] - w[0])], mid, [w[-1] + (w[-1] - mid[-1])]])
    return np.exp(e) if log else e


def figure(out: Path, design) -> str | None:
    """Heat map (grid, >= 2 parameters) or scatter of loss_mean; returns the file name."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    res = read_results(out / "results.csv")
    p = design.params
    loss = res["loss_mean"]
    fig, ax = plt.subplots(figsize=(6, 4.5))
    if design.method == "grid" and len(p) >= 2:
        xs, ys = np.unique(res[p[0].column]), np.unique(res[p[1].column])
        Z = np.full((ys.size, xs.size), np.nan)
        for x, y, l in zip(res[p[0].column], res[p[1].column], loss):
            i, j = np.searchsorted(ys, y), np.searchsorted(xs, x)
            if np.isfinite(l):
                Z[i, j] = l if np.isnan(Z[i, j]) else min(Z[i, j], l)
        mesh = ax.pcolormesh(_edges(xs, p[0].scale == "log"), _edges(ys, p[1].scale == "log"),
                             np.ma.masked_invalid(Z), shading="flat")
        fig.colorbar(mesh, ax=ax, label="loss_mean (J1+...+J6)" + (" (min over others)" if len(p) > 2 else ""))
        ax.set_ylabel(p[1].column)
        if p[1].scale == "log":
            ax.set_yscale("log")
        name = "heatmap_loss.png"
    else:
        ax.scatter(res[p[0].column], loss, s=12)
        ax.set_ylabel("loss_mean (J1+...+J6)")
        name = "scatter_loss.png"
    ax.set_xlabel(p[0].column)
    if p[0].scale == "log":
        ax.set_xscale("log")
    ax.set_title(f"sweep {design.scenario} / {design.controller}")
    fig.tight_layout()
    fig.savefig(out / name, dpi=100)
    plt.close(fig)
    return name


BEST_K = 10


def figures_extra(out: Path, design) -> list:
    """Parallel coordinates of the swept parameters coloured by loss (log axes where the
    scale is log; the best BEST_K sets drawn on top), and a bar chart of the best sets'
    J1..J6 means. Returns the file names written."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    res = read_results(out / "results.csv")
    p = design.params
    loss = res["loss_mean"]
    ok = np.isfinite(loss)
    if not np.any(ok):
        return []
    names = []
    order = np.argsort(np.where(ok, loss, np.inf))
    best = order[:min(BEST_K, int(ok.sum()))]
    cols = [q.column for q in p] + ["loss_mean"]
    data = np.stack([res[c] for c in cols], axis=1)
    logs = [q.scale == "log" for q in p] + [False]
    norm = np.empty_like(data)
    for j, lg in enumerate(logs):
        x = np.log10(np.maximum(data[:, j], 1e-300)) if lg else data[:, j]
        lo, hi = np.nanmin(x[ok]), np.nanmax(x[ok])
        norm[:, j] = (x - lo) / (hi - lo) if hi > lo else 0.5
    fig, ax = plt.subplots(figsize=(max(5, 1.6 * len(cols)), 4))
    cmap = plt.get_cmap("viridis_r")
    lmin, lmax = np.nanmin(loss[ok]), np.nanmax(loss[ok])
    for i in order[::-1]:
        if ok[i]:
            c = cmap((loss[i] - lmin) / (lmax - lmin) if lmax > lmin else 0.0)
            ax.plot(range(len(cols)), norm[i], color=c, lw=2.0 if i in best else 0.6, alpha=1.0 if i in best else 0.4)
    ax.set_xticks(range(len(cols)))
    ax.set_xticklabels([c + (" (log)" if lg else "") for c, lg in zip(cols, logs)])
    ax.set_ylabel("normalised value")
    ax.set_title(f"parallel coordinates ({len(best)} best in bold)")
    fig.tight_layout()
    fig.savefig(out / "parallel_coordinates.png", dpi=100)
    plt.close(fig)
    names.append("parallel_coordinates.png")

    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / len(best)
    for k, i in enumerate(best):
        label = ", ".join(f"{q.column}={res[q.column][i]:.4g}" for q in p)
        ax.bar(np.arange(6) + k * width, [res[f"J{j}_mean"][i] for j in range(1, 7)], width, label=label)
    ax.set_xticks(np.arange(6) + 0.4 - width / 2)
    ax.set_xticklabels([f"J{j}" for j in range(1, 7)])
    ax.set_yscale("log")
    ax.legend(fontsize=6)
    ax.set_title(f"best {len(best)} sets by loss_mean: J1..J6 (mean over seeds)")
    fig.tight_layout()
    fig.savefig(out / "best_sets.png", dpi=100)
    plt.close(fig)
    names.append("best_sets.png")
    return names
