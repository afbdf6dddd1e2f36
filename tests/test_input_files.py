"""Input files: every file-taking flag of every command refuses a directory, an empty file,
a binary file and a file of another kind with exit 2 and one line (no traceback, no --out
left behind), before anything is compiled; model files are strict (an unknown key names
the closest valid one; free text goes in `notes`); no file of the repository points
outside it."""

import subprocess
import tomllib
from pathlib import Path

import pytest

import uvms_jax as u
from sweeps.cli import build_parser, main
from uvms_jax.io import ModelError

ROOT = Path(__file__).resolve().parents[1]
MODEL = str(ROOT / "tests" / "models" / "phoenix_2link.toml")
DESIGN = str(ROOT / "docs" / "examples" / "sweep_small.toml")
EXAMPLES = ROOT / "docs" / "examples"
KIND = {"model": "model", "hydro": "hydro", "gains": "gains", "design": "design", "uncertainty": "uncertainty",
        "config": "tune", "sensors": "sensors", "mission": "mission", "params": "params",
        "logs": "logs"}                                                   # dest of a file flag -> what it reads
URDF = """<?xml version="1.0"?>
<robot name="tiny" xmlns:uvms="https://github.com/uvms-jax/urdf-hydrodynamics">
  <link name="base_link"><inertial><mass value="10"/>
    <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <link name="link_1"><inertial><origin xyz="0.1 0 0"/><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <joint name="joint_1" type="revolute"><parent link="base_link"/><child link="link_1"/><axis xyz="0 1 0"/></joint>
  {extra}
</robot>
"""


POSITIONAL = {"design": DESIGN, "controller": "proposed"}   # a good value of each positional argument


def _commands():
    sub = next(a for a in build_parser()._actions if hasattr(a, "choices") and isinstance(a.choices, dict))
    return sub.choices


def file_flags():
    """(command, flag or None for a positional, dest) of every argument that reads a file: a
    metavar FILE or *.toml (the rule of tests/test_formats_doc.py; --out excepted), or a dest
    that `sweeps.config.files` reads."""
    from sweeps.config.files import FLAG_KINDS
    for cmd, parser in _commands().items():
        for a in parser._actions:
            metavar = str(a.metavar or "")
            if (("FILE" in metavar or metavar.endswith(".toml")) and a.dest != "out") or a.dest in FLAG_KINDS:
                yield cmd, (a.option_strings[0] if a.option_strings else None), a.dest


FLAGS = sorted(file_flags(), key=str)


def _argv(cmd, flag, dest, bad, tmp_path):
    """A command line whose only bad input is `bad` given to `flag` (the 2-link model elsewhere)."""
    positionals = [a.dest for a in _commands()[cmd]._actions if not a.option_strings and a.dest != "help"]
    argv = [cmd] + [bad if d == dest else POSITIONAL[d] for d in positionals] + ["--out", str(tmp_path / "out")]
    if dest == "hydro":
        urdf = tmp_path / "tiny.urdf"
        urdf.write_text(URDF.format(extra=""))
        argv += ["--model", str(urdf)]
    elif dest != "model":
        argv += ["--model", MODEL]
    return argv + ([flag, bad] if flag else [])


def one_line_exit_2(capsys, argv, tmp_path):
    rc = main([str(a) for a in argv])
    _, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "out").exists(), "an output directory was left behind"
    return lines[0]


def test_every_file_flag_is_covered():
    from sweeps.config.files import FLAG_KINDS
    assert {d for _, _, d in FLAGS} <= set(KIND) == set(FLAG_KINDS)     # a new file flag: give it a kind
    assert len(FLAGS) >= 28                                  # 7 commands or more; cache reads no file


@pytest.mark.parametrize("cmd, flag, dest", FLAGS)
@pytest.mark.parametrize("bad", ["directory", "empty", "binary"])
def test_bad_file_exits_2_with_one_line(capsys, tmp_path, cmd, flag, dest, bad):
    path = tmp_path / ("input" if bad == "directory" else "input.toml")
    if bad == "directory":
        path.mkdir()
    else:
        path.write_bytes(b"" if bad == "empty" else b"\x00\x9f\x92\x96 PK\x03\x04")
    line = one_line_exit_2(capsys, _argv(cmd, flag, dest, path, tmp_path), tmp_path)
    assert str(path) in line and {"directory": "is a directory", "empty": "is empty",
                                  "binary": "is a binary file"}[bad] in line, line


def test_a_tune_directory_points_to_its_gains(capsys, tmp_path):
    run = tmp_path / "tune-s2"
    run.mkdir()
    (run / "gains.toml").write_text((EXAMPLES / "gains.toml").read_text())
    (run / "report.md").write_text("# report\n")
    line = one_line_exit_2(capsys, ["simulate", "--model", MODEL, "--gains", run, "--out", tmp_path / "out"], tmp_path)
    assert line.endswith(f"did you mean --gains {run / 'gains.toml'}?"), line


def test_a_directory_with_one_file_of_the_kind_is_suggested(capsys, tmp_path):
    d = tmp_path / "configs"
    d.mkdir()
    for name in ("sweep_small.toml", "sensors_bluerov2.toml", "gains.toml"):
        (d / name).write_text((EXAMPLES / name).read_text())
    line = one_line_exit_2(capsys, ["sweep", d, "--out", tmp_path / "out"], tmp_path)
    assert line.endswith(f"did you mean uvms sweep {d / 'sweep_small.toml'}?"), line
    line = one_line_exit_2(capsys, ["simulate", "--model", MODEL, "--sensors", d, "--out", tmp_path / "out"],
                           tmp_path)
    assert line.endswith(f"did you mean --sensors {d / 'sensors_bluerov2.toml'}?"), line


@pytest.mark.parametrize("cmd, flag, given, looks", [
    ("simulate", "--model", "gains.toml", "looks like a gains file (--gains)"),
    ("simulate", "--gains", "sweep_small.toml", "looks like a sweep design (uvms sweep)"),
    ("tune", "--config", "sweep_small.toml", "looks like a sweep design (uvms sweep)"),
    ("sweep", None, "tune.toml", "looks like a tune config (--config)"),
    ("simulate", "--uncertainty", "sensors_bluerov2.toml", "looks like a sensors file (--sensors)"),
    ("simulate", "--sensors", "uncertainty.toml", "looks like an uncertainty file (--uncertainty)"),
    ("simulate", "--hydro", "gains.toml", "looks like a gains file (--gains)"),
])
def test_a_file_of_another_kind_is_named(capsys, tmp_path, cmd, flag, given, looks):
    dest = "design" if flag is None else flag[2:]
    line = one_line_exit_2(capsys, _argv(cmd, flag, dest, EXAMPLES / given, tmp_path), tmp_path)
    assert "expected a" in line and line.endswith(looks), line


def test_a_model_file_of_the_other_format(capsys, tmp_path):
    toml_as_urdf = tmp_path / "m.urdf"
    toml_as_urdf.write_text(Path(MODEL).read_text())
    assert "is a TOML model file, not a URDF" in one_line_exit_2(
        capsys, ["simulate", "--model", toml_as_urdf, "--out", tmp_path / "out"], tmp_path)
    urdf_as_toml = tmp_path / "m.toml"
    urdf_as_toml.write_text(URDF.format(extra=""))
    assert "looks like XML (a URDF?)" in one_line_exit_2(
        capsys, ["simulate", "--model", urdf_as_toml, "--out", tmp_path / "out"], tmp_path)


def test_the_library_refuses_bad_files_with_one_line(tmp_path):
    (tmp_path / "d.urdf").mkdir()
    (tmp_path / "e.toml").write_text("  \n")
    for load, path, needle in [(u.load_model_file, tmp_path, "is a directory"),
                               (u.load_model_file, tmp_path / "e.toml", "is empty"),
                               (u.load_urdf, tmp_path / "d.urdf", "is a directory")]:
        with pytest.raises(ModelError, match=needle) as e:
            load(path)
        assert "\n" not in str(e.value)


# --- strict model files ---------------------------------------------------------------------

@pytest.mark.parametrize("edit, needle", [
    (("mass = 5454.54", "mas = 6000.0"), "[vehicle].mas: unknown key (did you mean mass?"),
    (("rho = 1000.0", "rh0 = 1025.0"), "[model].rh0: unknown key (did you mean rho?"),
    (("[vehicle]", "[vehical]"), "unknown table [vehical] (did you mean [vehicle]?"),
    (("base_rpy = [0.0, 0.0, 0.0]", "base_rpy = [0.0, 0.0, 0.0]\nkinematic = 'dh'"),
     "[arm].kinematic: unknown key (did you mean kinematics?"),
    (("theta_offset = 0.0", "theta_ofset = 0.0"), "[arm].link[0].theta_ofset: unknown key (did you mean theta_offset?"),
    (("theta_offset = 0.0", "origin_xyz = [0.0, 0.0, 0.0]"), "a key of kinematics = \"urdf\" links"),
    (("base_rpy = [0.0, 0.0, 0.0]", "tool_xyz = [0.0, 0.0, 0.1]"), "only with kinematics = \"urdf\""),
])
def test_an_unknown_model_key_is_an_error_naming_the_closest(tmp_path, edit, needle):
    text = Path(MODEL).read_text()
    assert edit[0] in text
    path = tmp_path / "m.toml"
    path.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(ModelError) as e:
        u.load_model_file(path)
    assert needle in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_notes_are_free_text_in_every_table(tmp_path):
    text = Path(MODEL).read_text()
    for table in ("[vehicle]", "[arm]", "[[arm.link]]"):
        text = text.replace(table, f'{table}\nnotes = "free text"', 1)
    path = tmp_path / "m.toml"
    path.write_text(text + '\n[notes]\nsource = "tests/models"\n')
    assert u.load_model_file(path).n_joints == 2


def test_a_preset_plus_changes_is_strict(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text('[model]\nbase = "phoenix_smart3s"\n[vehicle]\nactuator_time_constnt = 0.2\n')
    with pytest.raises(ModelError, match=r"actuator_time_constnt: unknown key \(did you mean actuator_time_constant"):
        u.load_model_file(path)


def test_every_model_file_of_the_repository_loads():
    from sweeps.config.files import looks_like
    files = [p for p in sorted((ROOT / "tests" / "models").glob("*.toml")) + sorted(EXAMPLES.glob("*.toml"))
             if looks_like(tomllib.loads(p.read_text())) == "model"]
    assert len(files) >= 2
    for p in files:
        u.load_model_file(p)
    for name in u.PRESETS:
        u.load_preset(name)


@pytest.mark.parametrize("extra, hydro, needle", [
    ('<uvms:hydrodynamics link="base_link" volum="0.01"/>', None, "unknown attribute 'volum' (did you mean volume?)"),
    ('<uvms:hydrodynamic link="base_link"/>', None, "unknown element (did you mean uvms:hydrodynamics?)"),
    ('<uvms:model rh0="1025"/>', None, "unknown attribute 'rh0' (did you mean rho?)"),
    ("", "[vehicle]\nbuoyancy = 90.0\ndamping_liner = [1.0, 1.0, 1.0, 0.1, 0.1, 0.1]\n",
     "[vehicle].damping_liner: unknown key (did you mean damping_linear?"),
    ("", "[vehicle]\nmass = 3.0\n", "[vehicle].mass: not a hydrodynamic key"),
    ("", "[vehical]\nbuoyancy = 90.0\n", "unknown table [vehical] (did you mean [vehicle]?"),
])
def test_urdf_and_side_file_keys_are_strict(tmp_path, extra, hydro, needle):
    urdf = tmp_path / "m.urdf"
    urdf.write_text(URDF.format(extra=extra))
    side = None
    if hydro is not None:
        side = tmp_path / "h.toml"
        side.write_text(hydro)
    with pytest.raises(ModelError) as e:
        u.load_urdf(urdf, hydro=side)
    assert needle in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_side_file_notes_are_free_text(tmp_path):
    urdf = tmp_path / "m.urdf"
    urdf.write_text(URDF.format(extra=""))
    side = tmp_path / "h.toml"
    side.write_text('notes = "top"\n[vehicle]\nnotes = "measured 2024"\nbuoyancy = 90.0\n'
                    '[[arm.link]]\nnotes = { source = "CAD" }\nvolume = 1e-4\n')
    assert float(u.load_urdf(urdf, hydro=side).arm.volume[0]) == pytest.approx(1e-4)


# --- the repository is self-contained ----------------------------------------------------------

def test_no_tracked_file_points_outside_the_repository():
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    outside = ("shared" + "/reference").encode(), ("../" + "shared").encode()     # not spelled out here
    bad = [name for name in files.decode().split("\0")
           if name and (ROOT / name).is_file() and any(s in (ROOT / name).read_bytes() for s in outside)]
    assert not bad, bad
