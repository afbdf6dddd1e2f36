"""docs/formats.md and the --help texts that point to it.

Every fenced example of docs/formats.md and every file in docs/examples/ parses through the
real parser of its format (parsing and validation only: no compilation, no simulation);
each format section names every key its parser reads; and no --help text points to a file
that does not exist, to design.md or to a source file, while every flag that reads a file
points to its section of docs/formats.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from sweeps.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "formats.md"
EXAMPLES = ROOT / "docs" / "examples"
FORMATS = ("model", "urdf", "hydro", "gains", "design", "uncertainty", "disturbances", "tune", "sensors", "logs",
           "params")
LANGUAGE = {"urdf": "xml", "params": "text"}     # the examples' fences (toml otherwise)
N_JOINTS = 6                      # the default preset's joints (the gains examples' [joints])
FILE_FLAGS = {"model", "hydro", "gains", "uncertainty", "config", "design", "sensors", "params",
              "export_params"}   # dests that read (or, export_params, write) a file
OUTPUTS = {"table1.md", "report.md"}      # files that commands write, named in their help
REPO_DIRS = ("docs", "sweeps", "uvms_jax", "tuning", "tests", "benchmarks", "notebooks")


def slug(title: str) -> str:
    """The anchor GitHub gives a heading."""
    return re.sub(r"[^\w\- ]", "", title.strip().lower()).replace(" ", "-")


def sections() -> dict:
    """{anchor: section text} of the level-2 sections of docs/formats.md."""
    out = {}
    for part in re.split(r"^## ", DOC.read_text(), flags=re.M)[1:]:
        title, _, body = part.partition("\n")
        out[slug(title)] = body
    return out


def blocks(text: str) -> list:
    """[(language, code)] of the fenced blocks of a markdown text."""
    return re.findall(r"^```(\w*)\n(.*?)^```", text, flags=re.M | re.S)


def example(anchor: str) -> tuple:
    (lang, code), = blocks(sections()[anchor])
    return lang, code


# --- the parsers, one per format -------------------------------------------------------

def _model_keys() -> dict:
    """{table: keys} of a model file, as the loader checks them."""
    from uvms_jax import io
    return {"model": set(io.MODEL_KEYS), "vehicle": set(io.VEHICLE_KEYS), "thrusters": set(io.THRUSTER_KEYS),
            "arm": set(io.ARM_KEYS), "link": set(io.LINK_KEYS).union(*io.JOINT_KEYS.values())}


def _write(tmp_path, text, name="example.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def parse_model(text, tmp_path):
    """The loader refuses unknown keys (a typo in the doc) itself."""
    from uvms_jax import load_model_file
    return load_model_file(_write(tmp_path, text))


def parse_urdf(text, tmp_path):
    from uvms_jax.urdf import load_urdf
    return load_urdf(_write(tmp_path, text, "example.urdf"))


def parse_hydro(text, tmp_path):
    from uvms_jax.urdf import load_urdf
    urdf = _write(tmp_path, example("urdf")[1], "example.urdf")
    return load_urdf(urdf, hydro=_write(tmp_path, text))


def parse_gains(text, tmp_path):
    from sweeps.config.gains import read_gains_file
    return read_gains_file(_write(tmp_path, text), N_JOINTS)


def parse_design(text, tmp_path):
    from sweeps.config.design import parse
    return parse(_write(tmp_path, text))


def parse_uncertainty(text, tmp_path):
    """read_spec, and the [montecarlo] settings as `uvms montecarlo` checks them."""
    from sweeps.config.uncertainty import read_spec
    from sweeps.columns import J_NAMES
    unc, mc = read_spec(_write(tmp_path, text))
    assert set(mc) <= {"samples", "seed", "failure"}, mc
    assert isinstance(mc.get("samples", 64), int) and mc.get("samples", 64) >= 1
    assert isinstance(mc.get("seed", 0), int)
    assert set(mc.get("failure", {})) <= set(J_NAMES)
    return unc


def parse_disturbances(text, tmp_path):
    from sweeps.config.uncertainty import disturbance_spec
    return disturbance_spec(_write(tmp_path, text), "uvms simulate")


def parse_tune(text, tmp_path):
    """uvms tune's own checks up to the first compilation: resolve, the gain space, the
    objective, the optimiser, the names of scenarios and controller."""
    from sweeps.commands import tune
    from sweeps.config.gains import paper_gains
    from sweeps.engine.mission import CONTROLLERS, SCENARIOS
    from tuning import gradient
    from tuning.objective import Objective
    from tuning.params import GainOption, GainSpace
    args = build_parser().parse_args(["tune", "--config", str(_write(tmp_path, text))])
    cfg = tune.resolve(args)
    assert set(cfg["scenarios"]) <= set(SCENARIOS) and cfg["controller"] in CONTROLLERS
    GainSpace.make(paper_gains(cfg["controller"], N_JOINTS), cfg["gain_options"], cfg["free"],
                   GainOption(tie=cfg["tie"]))
    Objective(weights=tuple(cfg["weights"]), risk=cfg["risk"], cvar_alpha=cfg["cvar_alpha"],
              stability_weight=cfg["stability_weight"], margin_fraction=cfg["margin_fraction"],
              r_max=cfg["r_max"], eps_theta=cfg["eps_theta"])
    gradient.optimizer(cfg["lr"], cfg["steps"], cfg["optimizer"], cfg["schedule"], cfg["clip"])
    assert cfg["mode"] in gradient.MODES
    return cfg


def parse_sensors(text, tmp_path):
    """The sensors file as every mission command reads it (the default control period)."""
    from sweeps.config.sensors import load
    return load(_write(tmp_path, text), N_JOINTS, control_dt=0.01)


def parse_logs(text, tmp_path):
    """The map file's own checks (keys, units, frames), reading no log."""
    import tomllib
    from sweeps.logs import mapfile
    return mapfile.parse(tomllib.loads(text), "example")


def parse_params(text, tmp_path):
    """The .params reader, and the ardusub controller's gains from it."""
    from sweeps.config import params_file
    pf = params_file.read(_write(tmp_path, text, "example.params"))
    assert params_file.ardusub_values(pf) and "FRAME_CONFIG" in pf.values
    return params_file.ardusub_gains(pf, N_JOINTS)


PARSERS = {"model": parse_model, "urdf": parse_urdf, "hydro": parse_hydro, "gains": parse_gains,
           "design": parse_design, "uncertainty": parse_uncertainty, "disturbances": parse_disturbances,
           "tune": parse_tune, "sensors": parse_sensors, "logs": parse_logs, "params": parse_params}


# --- the document -------------------------------------------------------------------

def test_the_doc_has_one_section_with_one_example_per_format():
    secs = sections()
    assert tuple(secs) == FORMATS
    for anchor in FORMATS:
        (lang, _), = blocks(secs[anchor])          # exactly one example
        assert lang == LANGUAGE.get(anchor, "toml"), anchor


def test_the_doc_links_to_its_own_sections():
    for target in re.findall(r"\]\(#([\w-]+)\)", DOC.read_text()):
        assert target in FORMATS, target


@pytest.mark.parametrize("anchor", FORMATS)
def test_doc_example_parses(anchor, tmp_path):
    assert PARSERS[anchor](example(anchor)[1], tmp_path) is not None


def test_doc_examples_mean_what_they_say(tmp_path):
    """A few values of the examples reach the parsed objects (the examples are not ignored)."""
    m = parse_model(example("model")[1], tmp_path)
    assert m.n_joints == 2 and m.actuators.allocation.shape == (6, 8) and m.name == "example_rov"
    u = parse_urdf(example("urdf")[1], tmp_path)
    assert u.n_joints == 1 and u.actuators.allocation.shape == (6, 4)
    assert float(u.actuators.tau_max[6]) == 9.0 and float(u.arm.q0[0]) == 0.5
    h = parse_hydro(example("hydro")[1], tmp_path)
    assert float(h.rho) == 1025.0 and float(h.arm.q0[0]) == 0.3
    assert float(h.vehicle.volume) == pytest.approx(138.0 / (1025.0 * 9.81))
    d = parse_design(example("design")[1], tmp_path)
    assert d.table.shape == (4, 2) and d.seeds == 2 and d.disturbance["current_scale"] == 0.2
    g = parse_gains(example("gains")[1], tmp_path)
    assert float(g["proposed"].beta) == pytest.approx(0.001) and np.asarray(g["joints"].Kp_q).shape == (N_JOINTS,)
    s = parse_sensors(example("sensors")[1], tmp_path)
    assert np.asarray(s.position.noise) == pytest.approx([0.2, 0.2, 0.02]) and float(s.position.period) == 1.0
    assert s.joints.noise.shape == (N_JOINTS,) and float(s.velocity.delay) == pytest.approx(0.05)


# every key that the code reads appears in its section as `key`

def _named(anchor):
    text = sections()[anchor]
    names = set(re.findall(r"`([\w.\[\]]+)", text)) | set(re.findall(r"<uvms:(\w+)", text))
    return names | {part.strip("[]") for n in names for part in n.split(".")}     # [vehicle.thrusters]


def test_model_section_names_every_key():
    missing = set().union(*_model_keys().values()) - {"thrusters", "link"} - _named("model")
    assert not missing, missing


def test_urdf_and_hydro_sections_name_every_key():
    from uvms_jax.urdf import _LINK_HYDRO, _MODEL_KEYS, _VEHICLE_HYDRO
    for anchor in ("urdf", "hydro"):
        missing = set(_VEHICLE_HYDRO + _LINK_HYDRO + _MODEL_KEYS[1:]) - _named(anchor)
        assert not missing, (anchor, missing)


def test_gains_section_names_every_gain():
    from sweeps.config.gains import TABLES, paper_gains
    named = _named("gains")
    for table in TABLES:
        assert f"[{table}]" in named, table
        missing = {f.name for f in dataclasses.fields(paper_gains(table, N_JOINTS))} - named
        assert not missing, (table, missing)


def test_design_section_names_every_key():
    from sweeps.config.design import PARAM_KEYS, SWEEP_KEYS
    from uvms_jax.scenarios import DisturbanceSpec
    keys = set(SWEEP_KEYS) - {"gains", "disturbance"} | set(PARAM_KEYS)
    keys |= {f.name for f in dataclasses.fields(DisturbanceSpec)}
    assert not keys - _named("design"), keys - _named("design")


def test_uncertainty_sections_name_every_quantity():
    from sweeps.config.uncertainty import DIST_KEYS, MODEL_KEYS as MC_MODEL_KEYS
    assert not set(MC_MODEL_KEYS + DIST_KEYS) - _named("uncertainty")
    assert not set(DIST_KEYS) - _named("disturbances")


def test_sensors_section_names_every_channel_and_key():
    from uvms_jax.sensors import CHANNELS, KEYS
    assert not set(CHANNELS + KEYS) - _named("sensors"), set(CHANNELS + KEYS) - _named("sensors")


def test_tune_section_names_every_setting():
    from sweeps.commands.tune import DEFAULTS
    keys = set(DEFAULTS) - {"gains"} | {"tie", "min", "max", "transform"}
    assert not keys - _named("tune"), keys - _named("tune")


# --- docs/examples ----------------------------------------------------------------------

EXAMPLE_FILES = sorted(p.name for p in EXAMPLES.glob("*.toml"))


@pytest.mark.parametrize("name", EXAMPLE_FILES)
def test_example_file_parses(name, tmp_path):
    """Each file names its format (a `docs/formats.md#ANCHOR` comment) and parses as it."""
    text = (EXAMPLES / name).read_text()
    anchor, = set(re.findall(r"docs/formats\.md#([\w-]+)", text))
    assert anchor in FORMATS
    assert PARSERS[anchor](text, tmp_path) is not None
    prose = re.sub(r"^```.*?^```", "", sections()[anchor], flags=re.M | re.S)
    if f"Example (`docs/examples/{name}`" in prose:    # the example the section shows is this file
        assert example(anchor)[1] == text, f"{name} differs from the example of docs/formats.md#{anchor}"


def test_example_files_exist():
    assert {"sweep_small.toml", "gains.toml", "uncertainty.toml", "disturbance.toml", "tune.toml",
            "sensors_bluerov2.toml"} <= set(EXAMPLE_FILES)


# --- the --help texts ---------------------------------------------------------------

def _subparsers():
    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return p, sub.choices


def _texts(parser):
    """The strings of a parser's help, as written (help=, description=, epilog=)."""
    strings = [parser.description or "", parser.epilog or ""]
    strings += [a.help or "" for a in parser._actions if a.help is not argparse.SUPPRESS]
    return "\n".join(strings)


def _helps(monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    top, subs = _subparsers()
    out = {"uvms": top.format_help() + _texts(top)}
    out.update({name: s.format_help() + "\n" + _texts(s) for name, s in subs.items()})
    return out


def test_help_points_only_to_existing_files(monkeypatch):
    anchors = set(sections())
    for cmd, text in _helps(monkeypatch).items():
        assert "design.md" not in text, cmd
        # Python files: the FILE.py placeholder of --controller FILE.py:ATTR, or a user's
        # controller file that ships in the repository (docs/examples/controllers/)
        py = [f for f in re.findall(r"[\w/]+\.py\b", text) if f != "FILE.py" and not (ROOT / f).is_file()]
        assert not py, (cmd, py)
        for path, anchor in re.findall(rf"(?<![\w/.$~-])((?:{'|'.join(REPO_DIRS)})/[\w./-]*\w)(?:#([\w-]+))?", text):
            assert (ROOT / path).exists(), (cmd, path)
            if anchor:
                assert path == "docs/formats.md" and anchor in anchors, (cmd, path, anchor)
        for md in re.findall(r"(?<![\w/.-])[\w.-]+\.md\b", text):      # a bare name: a file at the top or in docs/
            assert md in OUTPUTS or (ROOT / md).exists() or (ROOT / "docs" / md).exists(), (cmd, md)


def test_every_file_flag_points_to_its_format(monkeypatch):
    anchors = set(sections())
    _, subs = _subparsers()
    for cmd, parser in subs.items():
        for a in parser._actions:
            metavar = str(a.metavar or "")
            reads = a.dest in FILE_FLAGS
            if ("FILE" in metavar or metavar.endswith(".toml")) and a.dest != "out":
                assert reads, f"uvms {cmd} {a.option_strings or a.metavar}: a new file flag? add it to FILE_FLAGS"
            if reads:
                refs = re.findall(r"docs/formats\.md#([\w-]+)", a.help or "")
                assert refs and set(refs) <= anchors, f"uvms {cmd} {a.option_strings or a.metavar}: {a.help!r}"


def test_every_subcommand_help_shows_an_example(monkeypatch):
    """An 'Example:' epilog with a runnable `uvms COMMAND` line whose input files exist."""
    _, subs = _subparsers()
    for cmd, parser in subs.items():
        epilog = parser.epilog or ""
        assert "Example" in epilog, cmd
        lines = [ln.strip() for ln in epilog.splitlines() if ln.strip().startswith(f"uvms {cmd}")]
        assert lines, cmd
        top, _ = _subparsers()
        for ln in lines:
            argv = ln.split()[1:]
            top.parse_args(argv)                        # the flags exist (UsageError otherwise)
            for tok in argv:
                if tok.startswith(tuple(d + "/" for d in REPO_DIRS)):
                    path = re.sub(r"\.py:\w+$", ".py", tok)          # --controller FILE.py:ATTR
                    assert (ROOT / path).exists(), (cmd, tok)
