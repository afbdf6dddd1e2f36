"""ArduPilot parameter files: the three layouts in, a tuned set out (sweeps.config.params_file).

Round trips read -> write -> read in every layout and both firmwares give the same values
(float32, as the firmware stores them); bad input is one UsageError naming the file and line.
Cheap: text in tmp_path, no JAX program compiled.
"""

import numpy as np
import pytest

from sweeps.config import params_file as pfile
from sweeps.errors import UsageError
from uvms_jax.controllers.ardusub import params as P

MP = """# Mission Planner dump
ATC_ANG_RLL_P,6
ATC_RAT_RLL_P,0.135
PSC_ACCZ_P,0.5
SERIAL1_BAUD,57
FRAME_CONFIG,2
"""
MAVPROXY = """ATC_ANG_RLL_P    6.000000
ATC_RAT_RLL_P    0.135000   # a comment after the value
PSC_ACCZ_P\t0.500000
SERIAL1_BAUD     57
"""
QGC = """# Onboard parameters for Vehicle 1
#
# Stack: ArduPilot
# Vehicle-Id Component-Id Name Value Type
1\t1\tATC_ANG_RLL_P\t6.000000000000000000\t9
1\t1\tATC_RAT_RLL_P\t0.135000005364418030\t9
1\t1\tPSC_ACCZ_P\t0.500000000000000000\t9
1\t1\tSERIAL1_BAUD\t57\t6
"""


@pytest.mark.parametrize("text, layout", [(MP, "mp"), (MAVPROXY, "mavproxy"), (QGC, "qgc")])
def test_the_three_layouts_read_the_same(tmp_path, text, layout):
    """Each layout gives the same controller values; other names are kept but not taken."""
    f = tmp_path / "vehicle.params"
    f.write_text(text)
    pf = pfile.read(f)
    assert pf.layouts == (layout,)
    assert pf.values["SERIAL1_BAUD"] == 57.0
    vals = pfile.ardusub_values(pf)
    assert set(vals) == {"ATC_ANG_RLL_P", "ATC_RAT_RLL_P", "PSC_ACCZ_P"}
    assert np.float32(vals["ATC_RAT_RLL_P"]) == np.float32(0.135)
    g = pfile.ardusub_gains(pf, 4)
    assert float(g.ATC_ANG_RLL_P) == 6.0 and float(g.PSC_VELXY_P) == 6.0      # file value, Sub default


@pytest.mark.parametrize("fmt", pfile.FORMATS)
@pytest.mark.parametrize("firmware", ["4.5", "4.7"])
def test_round_trip(tmp_path, fmt, firmware):
    """read -> write -> read: the same float32 values in every layout and firmware (4.7 names
    converted back, PSC_ACCZ_P ×0.1 and the IMAXs ×0.01 / ×0.001 undone), sorted, with the header."""
    values = {"ATC_RAT_PIT_D": 0.0036, "PSC_ACCZ_P": 0.4321, "PSC_ACCZ_IMAX": 250.0, "PSC_VELXY_IMAX": 800.0,
              "PSC_POSZ_P": 2.5, "ATC_INPUT_TC": 0.1234567, "PSC_VELXY_P": 3.3}
    out = tmp_path / f"tuned-{fmt}-{firmware}.params"
    warnings = pfile.write(out, values, fmt=fmt, firmware=firmware, mission="depth_step", loss=0.125,
                           date="2026-01-01T00:00:00+00:00")
    assert warnings == []
    text = out.read_text()
    assert "# written by uvms tune" in text and "# mission: depth_step" in text and "# loss: 0.125" in text
    assert "# date: 2026-01-01" in text and f"# firmware: ArduSub {firmware}" in text
    back = pfile.read(out)
    names = list(back.values)
    assert names == sorted(names) and all(len(n) <= 16 for n in names)
    if firmware == "4.7":
        assert "PSC_D_ACC_P" in back.values and "PSC_ACCZ_P" not in back.values
        assert np.float32(back.values["PSC_D_ACC_P"]) == np.float32(0.1 * 0.4321)
        assert np.float32(back.values["PSC_D_ACC_IMAX"]) == np.float32(0.25)
        assert "PSC_D_POS_P" in back.values and "PSC_NE_VEL_P" in back.values
    got = pfile.ardusub_values(back)
    assert set(got) == set(values)
    for k, v in values.items():
        assert np.float32(got[k]) == np.float32(v), (k, got[k], v)
    # the written text of a read-back file is the same file again (stable)
    again = tmp_path / "again.params"
    pfile.write(again, got, fmt=fmt, firmware=firmware, mission="depth_step", loss=0.125,
                date="2026-01-01T00:00:00+00:00")
    assert again.read_text() == text


def test_float32_text_reads_back_exactly():
    """The shortest decimal of a float32: 0.135 (not 0.13500000536...), and every value reads back."""
    assert pfile.float32_text(0.135) == "0.135"
    assert pfile.float32_text(6.0) == "6"
    rng = np.random.default_rng(0)
    for x in rng.uniform(-1e4, 1e4, 200).tolist() + rng.uniform(0, 1e-3, 50).tolist():
        assert np.float32(float(pfile.float32_text(x))) == np.float32(x)


def test_warning_outside_the_declared_range():
    """ArduSub declares ATC_RAT_RLL_P 0 .. 0.3: 0.45 is written (the firmware takes it) with a warning."""
    text, warnings = pfile.render({"ATC_RAT_RLL_P": 0.45, "ATC_RAT_RLL_I": 0.1})
    assert "ATC_RAT_RLL_P,0.45" in text
    assert len(warnings) == 1 and "ATC_RAT_RLL_P" in warnings[0] and "0 .. 0.3" in warnings[0]
    assert P.outside_range("ATC_RAT_RLL_P", 0.45) and not P.outside_range("ATC_RAT_RLL_P", 0.2)


@pytest.mark.parametrize("text, needle", [
    ("ATC_ANG_RLL_P,6\nATC_RAT_RLL_P\n", "line 2: 'ATC_RAT_RLL_P' is not NAME,VALUE"),
    ("ATC_ANG_RLL_P,six\n", "line 1: ATC_ANG_RLL_P = 'six' is not a finite number"),
    ("ATC_ANG_RLL_P,nan\n", "is not a finite number"),
    ("# c\nTHIS_NAME_IS_TOO_LONG_FOR_MAVLINK,1\n", "line 2: 'THIS_NAME_IS_TOO_LONG_FOR_MAVLINK' is not an ArduPilot"),
    ("ATC_ANG_RLL_P,6\nATC_ANG_RLL_P,5\n", "line 2: ATC_ANG_RLL_P = 5 contradicts line 1"),
    ("1\t1\tATC_ANG_RLL_P\t6\n", "line 1"),
    ("ATC_ANG_RLL_P 6 7\n", "line 1"),
])
def test_malformed_lines_are_one_usage_error(tmp_path, text, needle):
    f = tmp_path / "bad.params"
    f.write_text(text)
    with pytest.raises(UsageError, match=None) as e:
        pfile.read(f)
    msg = str(e.value)
    assert needle in msg and str(f) in msg and "\n" not in msg


def test_bad_values_names_and_files(tmp_path):
    """A controller gain outside its bounds, a gain under both its 4.5 and 4.7 name, an unknown
    firmware or layout, a missing file, an empty file: one line each."""
    f = tmp_path / "v.params"
    f.write_text("ATC_RAT_RLL_P,5\n")
    with pytest.raises(UsageError, match=r"line 1: ATC_RAT_RLL_P = 5 lies outside 0 \.\. 0\.3"):
        pfile.ardusub_values(pfile.read(f))
    f.write_text("PSC_ACCZ_P,0.5\nPSC_D_ACC_P,0.05\n")
    with pytest.raises(UsageError, match="line 2: PSC_D_ACC_P is PSC_ACCZ_P under its 4.7 name, already given on line 1"):
        pfile.ardusub_values(pfile.read(f))
    with pytest.raises(UsageError, match=r"--firmware 4\.6: unknown ArduSub version \(choose from 4\.5, 4\.7\)"):
        pfile.render({"ATC_RAT_RLL_P": 0.1}, firmware="4.6")
    with pytest.raises(UsageError, match="--params-format xml"):
        pfile.render({"ATC_RAT_RLL_P": 0.1}, fmt="xml")
    with pytest.raises(UsageError, match="no such parameter file"):
        pfile.read(tmp_path / "missing.params")
    (tmp_path / "empty.params").write_text("# nothing\n")
    with pytest.raises(UsageError, match="holds no parameters"):
        pfile.read(tmp_path / "empty.params")
    with pytest.raises(UsageError, match="not an ArduSub parameter"):
        pfile.export_values(P.SPEC.defaults(0), ["K_p"])


def test_rename_table_is_invertible_and_names_fit():
    """Every 4.7 name is at most 16 characters and maps back to its 4.5 name and value."""
    for old, (new, factor) in P.RENAMES_4_7.items():
        assert len(new) <= 16 and old in P.BY_NAME
        assert P.from_firmware(*P.to_firmware(old, 2.0, "4.7")) == (old, pytest.approx(2.0))
    assert P.to_firmware("ATC_RAT_RLL_P", 0.1, "4.7") == ("ATC_RAT_RLL_P", 0.1)


def test_export_values_of_tuned_gains(tmp_path):
    """The tuned gains of a Gains pytree, by name, sorted: what --export-params writes."""
    g = P.SPEC.defaults(0)
    vals = pfile.export_values(g, ["PSC_VELXY_P", "ATC_ANG_RLL_P"])
    assert list(vals) == ["ATC_ANG_RLL_P", "PSC_VELXY_P"] and vals["PSC_VELXY_P"] == 6.0
