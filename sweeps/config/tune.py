"""Tune configs: the settings of `uvms tune` from its defaults, a `--config` TOML ([tune] and
[tune.gains.NAME], docs/formats.md#tune) and its flags (flags win), validated."""

from __future__ import annotations

import math

from uvms_jax.types import CURRENT_MODELS

from ..columns import J_NAMES
from ..errors import UsageError
from .files import read_toml
from .sensors import read_tables
from .uncertainty import read_spec

# flags that a [tune] table may set, with their defaults (None: required elsewhere / computed)
DEFAULTS = {
    "scenario": "S2", "controller": "proposed", "gains": None, "duration": None, "seeds": 8, "seed": 0,
    "steps": 60, "lr": 0.3, "optimizer": "adam", "schedule": "cosine", "clip": 1.0, "mode": "reverse",
    "checkpoint": 1, "free": None, "tie": "axis", "weights": "J1=1,J2=1,J3=1,J4=1,J5=1,J6=1",
    "risk": "mean", "cvar_alpha": 0.25, "stability_weight": 10.0, "margin_fraction": 0.1, "r_max": None,
    "eps_theta": 1e8, "patience": 15, "time_limit": None, "holdout": 64, "baselines": "",
    "budget_factor": 5.0, "baseline_seconds": None, "population": 16, "pareto": 0, "uncertainty": None, "current_model": "fossen",
    "control_dt": None, "substeps": None, "delay": None, "sensors": None, "starts": 1, "start_spread": 0.5,
    "adjoint_clip": "auto", "mission": None, "params": None, "export_params": None, "params_format": "mp",
    "firmware": "4.5", "line_search": False, "presearch": 0,
}
PRESEARCH_AUTO_CAP = 50      # --presearch auto: generations at most (it stops once the gradient is compiled)


def resolve(args) -> dict:
    """The run's settings: defaults < [tune] of --config < flags; validated (UsageError)."""
    cfg, gain_opts, tune = dict(DEFAULTS), {}, {}
    if args.config:
        data = read_toml(args.config, "tune")
        tune = data.get("tune", {})
        if set(data) - {"tune"} or not isinstance(tune, dict):
            raise UsageError(f"{args.config}: expected one [tune] table")
        gain_opts = tune.pop("gains", {})
        for k, v in tune.items():
            if k not in DEFAULTS:
                raise UsageError(f"{args.config}: [tune].{k}: unknown setting (expected {', '.join(DEFAULTS)})")
            cfg[k] = ",".join(map(str, v)) if isinstance(v, list) and k in ("free", "baselines", "scenario") else v
    for k in DEFAULTS:
        v = getattr(args, k, None)
        if v is not None:
            cfg[k] = v
    for k in ("seeds", "steps", "patience", "holdout", "population", "starts"):
        v = cfg[k]
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise UsageError(f"--{k.replace('_', '-')} must be a positive integer, got {v!r}")
    if isinstance(cfg["checkpoint"], bool):                            # TOML checkpoint = true | false
        cfg["checkpoint"] = int(cfg["checkpoint"])
    if not isinstance(cfg["checkpoint"], int) or not 0 <= cfg["checkpoint"] <= 8:
        raise UsageError(f"--checkpoint must be an integer from 0 to 8 (levels), got {cfg['checkpoint']!r}")
    if cfg["population"] < 4:
        raise UsageError(f"--population must be at least 4 (CMA-ES needs 2 parents), got {cfg['population']}")
    if isinstance(cfg["pareto"], bool) or not isinstance(cfg["pareto"], int) or cfg["pareto"] < 0 or cfg["pareto"] == 1:
        raise UsageError(f"--pareto must be 0 (off) or an integer >= 2, got {cfg['pareto']!r}")
    for k in ("lr", "clip", "budget_factor", "eps_theta", "start_spread"):
        v = cfg[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise UsageError(f"--{k.replace('_', '-')} must be a positive number, got {v!r}")
    cfg["adjoint_clip"] = adjoint_clip(cfg["adjoint_clip"])
    for k in ("duration", "time_limit", "r_max", "adjoint_clip", "baseline_seconds"):
        if k == "adjoint_clip" and cfg[k] == "auto":
            continue
        v = cfg[k]
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0)):
            raise UsageError(f"--{k.replace('_', '-')} must be a positive number, got {v!r}")
    from .job import plant_settings
    plant_settings(cfg["control_dt"], cfg["substeps"], cfg["delay"], cfg["duration"])
    for k, read in (("sensors", read_tables), ("uncertainty", read_spec)):
        if cfg[k] is not None:                       # a missing or malformed file fails here, before any work
            if not isinstance(cfg[k], str):
                raise UsageError(f"--{k} must be a file path, got {cfg[k]!r}")
            read(cfg[k])
    if cfg["current_model"] not in CURRENT_MODELS:
        raise UsageError(f"--current-model must be one of {', '.join(CURRENT_MODELS)}, got {cfg['current_model']!r}")
    cfg["weights"] = parse_weights(cfg["weights"])
    cfg["scenarios"] = [s.strip() for s in str(cfg["scenario"]).split(",") if s.strip()]
    from .mission_args import tune_missions
    tune_missions(cfg, getattr(args, "scenario", None) is not None or "scenario" in tune)   # --mission files
    cfg["free"] = None if not cfg["free"] else [s.strip() for s in str(cfg["free"]).split(",") if s.strip()]
    cfg["baselines"] = [s.strip() for s in str(cfg["baselines"] or "").split(",") if s.strip()]
    from tuning.baselines import METHODS
    for b in cfg["baselines"]:
        if b not in METHODS:
            raise UsageError(f"--baselines: unknown method {b!r} (choose from {', '.join(METHODS)})")
    cfg["gain_options"] = gain_options(gain_opts, args.config)
    _check_params(cfg)
    if not isinstance(cfg["line_search"], bool):
        raise UsageError(f"[tune].line_search must be true or false, got {cfg['line_search']!r}")
    if cfg["line_search"] and (cfg["starts"] > 1 or cfg["pareto"]):
        raise UsageError("--line-search takes one start and no --pareto (drop --starts / --pareto)")
    cfg["presearch"] = _presearch(cfg["presearch"])
    if cfg["presearch"] and (cfg["starts"] > 1 or cfg["pareto"]):
        raise UsageError("--presearch runs before one descent: drop --starts / --pareto, or --presearch")
    return cfg


def _presearch(v):
    """--presearch: 0 (off), N generations (an integer >= 0), or "auto"."""
    if isinstance(v, str) and v.strip() == "auto":
        return "auto"
    try:
        n = int(v) if not isinstance(v, bool) and (isinstance(v, int) or str(v).strip().isdigit()) else None
    except ValueError:
        n = None
    if n is None or n < 0:
        raise UsageError(f"--presearch must be auto or a number of generations >= 0, got {v!r}")
    return n


def _check_params(cfg) -> None:
    """--params readable, --export-params with a known layout and firmware (before any work)."""
    from . import params_file
    if cfg["params"] is not None:
        params_file.read(cfg["params"])
    params_file.check_format(cfg["params_format"])
    params_file.check_firmware(cfg["firmware"])
    if cfg["export_params"] is not None and cfg["controller"] != "ardusub":
        raise UsageError(f"--export-params writes the ardusub controller's parameters; --controller is "
                         f"{cfg['controller']!r} (use --controller ardusub)")


def parse_weights(text) -> list:
    """'J1=1,J8=1e-5' (or a {J: w} table) -> 8 weights (unnamed: 0)."""
    w = [0.0] * 8
    items = text.items() if isinstance(text, dict) else (
        (p.split("=", 1) if "=" in p else (p, None)) for p in str(text).split(",") if p.strip())
    for name, val in items:
        name = name.strip()
        if name not in J_NAMES:
            raise UsageError(f"--weights: unknown index {name!r} (J1..J8)")
        try:
            x = float(val)
        except (TypeError, ValueError):
            raise UsageError(f"--weights: {name} needs a number, e.g. {name}=1") from None
        if not (math.isfinite(x) and x >= 0):
            raise UsageError(f"--weights: {name} must be finite and >= 0, got {val}")
        w[J_NAMES.index(name)] = x
    if not any(w):
        raise UsageError("--weights: at least one weight must be > 0")
    return w


def gain_options(raw: dict, where) -> dict:
    """[tune.gains.NAME] tables -> {name: GainOption}."""
    from tuning.params import GainOption
    out = {}
    if not isinstance(raw, dict):
        raise UsageError(f"{where}: [tune.gains] must be a table of tables")
    for name, t in raw.items():
        if not isinstance(t, dict):
            raise UsageError(f"{where}: [tune.gains.{name}] must be a table")
        bad = set(t) - {"tie", "min", "max", "transform"}
        if bad:
            raise UsageError(f"{where}: [tune.gains.{name}].{sorted(bad)[0]}: unknown key (tie, min, max, transform)")
        out[name] = GainOption(tie=t.get("tie", "axis"), lower=t.get("min"), upper=t.get("max"),
                               transform=t.get("transform"))       # None: from the controller's spec
    return out


def adjoint_clip(v):
    """--adjoint-clip's setting: "auto", None for "off", else the number as given (checked
    with the other positive numbers)."""
    if isinstance(v, str):
        t = v.strip().lower()
        if t in ("auto", "off"):
            return None if t == "off" else "auto"
        try:
            return float(t)
        except ValueError:
            raise UsageError(f"--adjoint-clip must be a positive number, auto or off, got {v!r}") from None
    return v
