"""--params and --export-params on the commands (`sweeps.config.params_file`, the ardusub
controller): what a parameter file seeds, what a tune run exports, bad input. Nothing here
compiles a mission: the job description (--print-job) shows the gains that would run."""

import json

import numpy as np
import pytest

from sweeps.cli import main

PRESET = ["--preset", "bluerov2_heavy_alpha5", "--controller", "ardusub", "--scenario", "S1", "--duration", "0.1"]


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _gains(capsys, *argv):
    rc, out, err = run(capsys, "simulate", *PRESET, *argv, "--print-job")
    assert rc == 0, err
    return json.loads(out)["missions"][0]["gains"]["ardusub"]


def test_params_seed_the_ardusub_gains_in_every_layout(capsys, tmp_path):
    """The three layouts give the same gains: the file's values where it has them (4.7 names
    converted back), the Sub defaults elsewhere; names the controller does not use are ignored."""
    from uvms_jax.controllers.ardusub import params as P
    default = _gains(capsys)
    assert default == {k: pytest.approx(v) for k, v in default.items()}
    texts = {"mp": "ATC_RAT_RLL_P,0.2\nPSC_POSZ_P,2.5\nFRAME_CONFIG,2\n",
             "mavproxy": "ATC_RAT_RLL_P    0.2\nPSC_POSZ_P 2.5\nFRAME_CONFIG 2\n",
             "qgc": "1\t1\tATC_RAT_RLL_P\t0.2\t9\n1\t1\tPSC_POSZ_P\t2.5\t9\n1\t1\tFRAME_CONFIG\t2\t2\n"}
    got = {}
    for fmt, text in texts.items():
        f = tmp_path / f"{fmt}.params"
        f.write_text(text)
        got[fmt] = _gains(capsys, "--params", f)
    assert got["mp"] == got["mavproxy"] == got["qgc"]
    g = got["mp"]
    assert g["ATC_RAT_RLL_P"] == pytest.approx(0.2) and g["PSC_POSZ_P"] == pytest.approx(2.5)
    changed = {k for k in g if g[k] != default[k]}
    assert changed == {"ATC_RAT_RLL_P", "PSC_POSZ_P"} and set(g) == set(P.NAMES)


def test_export_reimports_to_the_same_float32_gains(tmp_path):
    """What `uvms tune --export-params` writes of tuned float32 gains, read back with --params,
    is the same float32 gains bit for bit (so the same program gives the same J's); in every
    layout and for both firmware versions."""
    import jax.numpy as jnp
    from sweeps.config import params_file
    from uvms_jax.controllers.ardusub import params as P
    from sweeps.config.job import params_gains
    from sweeps.config.controllers import resolve
    rng = np.random.default_rng(0)
    defaults = P.SPEC.defaults(4, jnp.float32)
    free = [n for n in P.TUNED][:12]
    tuned = defaults
    import dataclasses
    for n in free:                                   # tuned values: the defaults moved by up to ±30 %
        v = np.float32(np.asarray(getattr(defaults, n)) * (1 + 0.3 * rng.uniform(-1, 1)) + 1e-3)
        tuned = dataclasses.replace(tuned, **{n: jnp.asarray(v, jnp.float32)})
    values = params_file.export_values(tuned, free)
    entry = resolve("ardusub")
    for fmt in params_file.FORMATS:
        for fw in ("4.5", "4.7"):
            f = tmp_path / f"t-{fmt}-{fw}.params"
            params_file.write(f, values, fmt, fw, mission="S1", loss=1.0)
            back = params_gains(f, entry, P.SPEC, 4)
            for n in free:
                a = np.asarray(getattr(back, n), np.float32)
                assert a.tobytes() == np.asarray(getattr(tuned, n), np.float32).tobytes(), (fmt, fw, n)


@pytest.mark.parametrize("argv, needle", [
    (["simulate", "--preset", "bluerov2_heavy_alpha5", "--params", "{good}"], "seed the ardusub controller's gains"),
    (["simulate", *PRESET, "--params", "{bad}"], "line 2"),
    (["simulate", *PRESET, "--params", "{missing}"], "no such parameter file"),
    (["simulate", *PRESET, "--params", "{good}", "--gains", "{gains}"], "both set the controller's gains"),
    (["tune", *PRESET, "--export-params", "{out}", "--firmware", "4.6"], "--firmware 4.6: unknown ArduSub version"),
    (["tune", "--preset", "bluerov2_heavy_alpha5", "--export-params", "{out}"], "use --controller ardusub"),
    (["tune", *PRESET, "--free", "ATC_RAT_RLL_Q"], "unknown gain 'ATC_RAT_RLL_Q'"),
    (["montecarlo", "--preset", "bluerov2_heavy_alpha5", "--params", "{good}"], "add it to --controllers"),
])
def test_bad_params_input_exits_2_with_one_line(capsys, tmp_path, argv, needle):
    files = {"good": tmp_path / "good.params", "bad": tmp_path / "bad.params", "missing": tmp_path / "none.params",
             "gains": tmp_path / "gains.toml", "out": tmp_path / "out.params"}
    files["good"].write_text("ATC_RAT_RLL_P,0.2\n")
    files["bad"].write_text("ATC_RAT_RLL_P,0.2\nATC_RAT_PIT_P 0.2 0.3 x\n")
    files["gains"].write_text("[ardusub]\nATC_RAT_RLL_P = 0.3\n")
    argv = [a.format(**files) for a in argv]
    rc, _, err = run(capsys, *argv, "--out", tmp_path / "o")
    assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists() and not files["out"].exists()
