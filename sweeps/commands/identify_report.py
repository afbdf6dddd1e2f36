"""The files `uvms identify` writes: the identified model file (the input model's TOML with the
fitted values, priors and provenance in comments), report.json / report.md and the
measured-vs-simulated plots."""

from __future__ import annotations

import copy
import datetime
import math
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..output import write_json

NOT_IN_MODEL = ("thrust_gain", "thrust_asymmetry", "payload", "current")     # reported, not representable in a model file


def _fmt(x) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return repr(x) if math.isfinite(x) else ("inf" if x > 0 else "-inf" if x < 0 else "nan")
    if isinstance(x, str):
        return '"' + x.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(x, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_fmt(v) for v in list(x)) + "]"
    raise TypeError(f"cannot write {type(x).__name__} to TOML")


def toml_text(spec: dict, prefix="") -> str:
    """A small TOML writer for model specs: tables, arrays of tables, numbers, strings, arrays."""
    lines, subs, arrays = [], [], []
    for k, v in spec.items():
        if isinstance(v, dict):
            subs.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(t, dict) for t in v):
            arrays.append((k, v))
        else:
            lines.append(f"{k} = {_fmt(v)}")
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in subs:
        name = f"{prefix}{k}"
        out += f"\n[{name}]\n" + toml_text(v, name + ".")
    for k, v in arrays:
        for t in v:
            out += f"\n[[{prefix}{k}]]\n" + toml_text(t, f"{prefix}{k}.")
    return out


def _source_spec(args):
    import uvms_jax.io as io
    if args.model and args.model.endswith(".urdf"):
        return None
    if args.model:
        spec = io.read_toml(args.model)
        return io._with_base(spec, args.model)          # a file over a preset: written out whole
    return io.preset_spec(args.preset or io.DEFAULT_PRESET)


def write_model(path: Path, args, model, free, theta, unc, pb, info) -> None:
    """The identified model file; for a URDF input model, a note instead (values in report.json)."""
    import jax.numpy as jnp

    from uvms_jax.identify import params
    spec = _source_spec(args)
    if spec is None:
        path.with_suffix(".txt").write_text("The model is a URDF: the identified values are in report.json "
                                            "(write them into the URDF's <uvms:...> elements).\n")
        return
    spec = copy.deepcopy(spec)
    ident = params.apply(model, free, jnp.asarray(theta))
    held = [n for n, val in (info.get("fixed") or {}).items() if val is not None]     # --fix NAME=VALUE
    v, kinds = spec.setdefault("vehicle", {}), {n.split(".")[0].split("@")[0] for n in list(free) + held}
    iv = ident.vehicle
    if "added_mass" in kinds:
        v["added_mass"] = np.asarray(iv.added_mass).tolist()
        v.pop("added_mass_point", None)
    if kinds & {"damping_linear", "damping_quadratic"}:
        v["damping_linear"] = np.asarray(iv.damping_linear).tolist()
        v["damping_quadratic"] = np.asarray(iv.damping_quadratic).tolist()
        v.pop("damping_point", None)
    if "buoyancy" in kinds:
        v.pop("buoyancy", None)
        v["volume"] = float(iv.volume)
    if "cob" in kinds:
        v["cob"] = np.asarray(iv.cob).tolist()
    if "time_constant" in kinds:
        tc = np.asarray(ident.actuators.time_constant).tolist()
        if "thrusters" in v:
            v["thrusters"]["time_constant"] = tc
        else:
            v["actuator_time_constant"] = tc
    links = spec.get("arm", {}).get("link", [])
    for n in list(free) + held:
        kind, _, sub = n.partition(".")
        if kind in ("friction", "friction_coulomb") and links:
            key = "friction_viscous" if kind == "friction" else "friction_coulomb"
            j = int(sub) - 1
            links[j][key] = float(getattr(ident.arm, key)[j])
    m = spec.setdefault("model", {})
    m["name"] = f"{m.get('name', model.name) or 'model'}_identified"
    head = [f"# identified by uvms identify, {datetime.datetime.now().isoformat(timespec='seconds')}",
            f"# from the model {info['model'] or 'default preset'} and the logs {' '.join(info['logs'] or [])}",
            f"# experiments {', '.join(info['experiments'])}; held out: {', '.join(info['holdout']) or 'none'}",
            f"# {info['iterations']} Levenberg-Marquardt iterations, converged: {info['converged']}",
            "# parameter: prior -> identified +- standard error (95 % interval)"]
    for i, n in enumerate(free):
        note = "" if unc["determined"][i] else "  NOT DETERMINED by the data"
        where = "  (not in this file: an input or experiment parameter)" if n.split(".")[0].split("@")[0] in NOT_IN_MODEL else ""
        head.append(f"#   {n}: {float(pb.prior[i]):.6g} -> {unc['value'][i]:.6g} +- {unc['std'][i]:.3g} "
                    f"({unc['lo95'][i]:.6g}, {unc['hi95'][i]:.6g}){note}{where}")
    for a, b, r in unc["correlated"]:
        head.append(f"#   correlated: {a} ~ {b} ({r:+.3f})")
    text = "\n".join(head) + "\n" + toml_text(spec)
    path.write_text(text)
    import uvms_jax
    try:
        uvms_jax.load_model_file(path)
    except Exception as e:          # the file must be readable by --model
        raise UsageError(f"{path}: the identified model does not load back ({e})") from None


def _param_rows(free, pb, unc):
    rows = {}
    for i, n in enumerate(free):
        rows[n] = {"prior": float(pb.prior[i]), "value": float(unc["value"][i]), "std": float(unc["std"][i]),
                   "ci95": [float(unc["lo95"][i]), float(unc["hi95"][i])], "rel_std": float(unc["rel_std"][i]),
                   "determined": bool(unc["determined"][i]), "infinite": bool(unc["infinite"][i])}
    return rows


def write_reports(out: Path, free, pb, unc, fits, per_exp, info) -> None:
    rows = _param_rows(free, pb, unc)
    data = {"parameters": rows, "correlated": [{"a": a, "b": b, "r": r} for a, b, r in unc["correlated"]],
            "fit": fits, "fit_per_experiment": per_exp, "s2": unc["s2"], "dof": unc["dof"],
            "measurements": unc["m"], "info": info}
    write_json(out / "report.json", data)
    md = ["# uvms identify", "", f"Experiments: {', '.join(info['experiments'])}; held out: "
          f"{', '.join(info['holdout']) or 'none'}. {info['iterations']} LM iterations "
          f"(converged: {info['converged']}), s² = {unc['s2']:.3g} (residuals in units of the sensors' noise), "
          f"fit {info['fit_s']:.1f} s, wall {info['wall_s']:.1f} s.", "",
          "| parameter | prior | identified | std error | 95 % interval | |", "|---|---|---|---|---|---|"]
    for n, r in rows.items():
        flag = "infinite: the data cannot tell" if r["infinite"] else ("not determined" if not r["determined"] else "")
        md.append(f"| {n} | {r['prior']:.6g} | {r['value']:.6g} | {r['std']:.3g} | "
                  f"[{r['ci95'][0]:.6g}, {r['ci95'][1]:.6g}] | {flag} |")
    if unc["correlated"]:
        md += ["", "Correlated pairs (|r| > 0.95): only their combination is determined:", ""]
        md += [f"- {a} ~ {b}: {r:+.3f}" for a, b, r in unc["correlated"]]
    md += ["", "Fit % = 100 (1 − NRMSE) per channel:", "", "| channel | " + " | ".join(fits) + " |",
           "|---|" + "---|" * len(fits)]
    chans = sorted({c for f in fits.values() for c in f})
    for c in chans:
        md.append(f"| {c} | " + " | ".join(f"{fits[k].get(c, float('nan')):.1f}" for k in fits) + " |")
    (out / "report.md").write_text("\n".join(md) + "\n")


def summary(free, pb, unc, fits, info) -> str:
    lines = [f"{'parameter':<24}{'prior':>12}{'identified':>14}{'std':>11}  95 % interval"]
    for i, n in enumerate(free):
        flag = "" if unc["determined"][i] else "  (not determined)"
        lines.append(f"{n:<24}{float(pb.prior[i]):>12.5g}{unc['value'][i]:>14.6g}{unc['std'][i]:>11.3g}  "
                     f"[{unc['lo95'][i]:.5g}, {unc['hi95'][i]:.5g}]{flag}")
    for k, f in fits.items():
        v = [x for x in f.values() if np.isfinite(x)]
        lines.append(f"fit % {k}: mean {np.mean(v):.1f} over {len(v)} channels" if v else f"fit % {k}: -")
    return "\n".join(lines)


def plots(out: Path, pb, layout, pred, holdout=None) -> None:
    """plots/<experiment>.png: each compared channel component, measured (dots) and simulated (line)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from uvms_jax.identify.solve import COMPONENTS, _euler
    d = out / "plots"
    d.mkdir(exist_ok=True)
    sets = [(pb, layout, pred, "")] + ([(holdout[0], holdout[1], holdout[2], " (held out)")] if holdout else [])
    for p, lay, pr, tag in sets:
        for exp in dict.fromkeys(lay.seg_experiment):
            segs = np.array([e == exp for e in lay.seg_experiment])
            rows = []
            for ch, o in p.obs.items():
                ok = lay.valid[ch] & segs[:, None]
                t, y, yh = lay.times[ch][ok], np.asarray(o.y)[ok], np.asarray(pr[ch])[ok]
                base = ch.split(".")[0]
                if base == "quat":
                    y, yh = _euler(y / np.linalg.norm(y, axis=1, keepdims=True)), _euler(yh)
                for j, nm in enumerate(COMPONENTS.get(base, [str(i + 1) for i in range(y.shape[1])])):
                    rows.append((f"{ch}.{nm}", t, y[:, j], yh[:, j]))
            if not rows:
                continue
            fig, axes = plt.subplots(len(rows), 1, figsize=(8, 1.6 * len(rows)), sharex=True, squeeze=False)
            for ax, (label, t, y, yh) in zip(axes[:, 0], rows):
                order = np.argsort(t)
                ax.plot(t[order], y[order], ".", ms=2, label="measured")
                ax.plot(t[order], yh[order], "-", lw=1, label="simulated")
                ax.set_ylabel(label, fontsize=8)
            axes[0, 0].set_title(f"{exp}{tag}: measured vs simulated (segments from their fitted starts)")
            axes[0, 0].legend(fontsize=7, loc="upper right")
            axes[-1, 0].set_xlabel("t [s]")
            fig.tight_layout()
            safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in exp)
            fig.savefig(d / f"{safe}.png", dpi=80)
            plt.close(fig)
