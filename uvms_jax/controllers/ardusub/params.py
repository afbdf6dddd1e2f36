"""The ArduSub 4.5 parameters the `ardusub` controller reads: names, Sub defaults, declared
ranges, units, which are tuned, and the 4.7 renames.

Each row is `Param(name, default, range, unit, tuned, doc, source)`. Defaults are what a
BlueROV2 owner sees on a fresh ArduSub 4.5: the library default unless Sub overrides it,
in this order of precedence (as the firmware applies them):

    1. ArduSub/Parameters.cpp `defaults_table` (AP_Param::set_defaults_from_table): ATC_ACCEL_Y_MAX
       110000, ATC_RATE_Y_MAX 180, MOT_PWM_MIN 1100, MOT_PWM_MAX 1900, PSC_JERK_Z 50, WPNAV_SPEED
       100, PSC_VELXY_P 6 (and PILOT_SPEED_UP 100, which the guided mode modelled here does not
       read); and `AP_Param::set_by_name("MOT_THST_HOVER", 0.5)` (forced, "ROVs are neutral
       buoyancy": the controller's hover throttle is the constant HOVER below);
    2. libraries/AC_AttitudeControl/AC_AttitudeControl_Sub.{h,cpp}: AC_ATC_SUB_ANGLE_P 6 on all
       three axes, AC_ATC_SUB_ACCEL_Y_MAX 110000, the rate PIDs (RP: P 0.135, I 0.09, D 0.0036,
       IMAX 0.444, FLTT = FLTD 30 Hz, FLTE 0; YAW: P 0.18, I 0.018, D 0, IMAX 0.222, FLTT = FLTD
       5 Hz, FLTE 0; FF 0);
    3. libraries/AC_AttitudeControl/AC_PosControl.cpp, the `APM_BUILD_ArduSub` block:
       POS_Z_P 3, VEL_Z_P 8 (I = D = 0 by the constructor), VEL_Z_IMAX 1000, VEL_Z FLTE = FLTD 5,
       ACC_Z P 0.5, I 0.1, D 0, IMAX 100, FLTE 20 (FLTT = FLTD 0 by the constructor), POS_XY_P 1,
       VEL_XY P 1 (-> 6 by 1.), I 0.5, D 0, IMAX 1000, FLTE = FLTD 5;
    4. libraries/AC_AttitudeControl/AC_AttitudeControl.cpp: ATC_INPUT_TC 0.15, ATC_RATE_FF_ENAB 1,
       ATC_ACCEL_R/P_MAX 110000, ATC_RATE_R/P_MAX 0 (off);
    5. ANGLE_MAX 3000 (DEFAULT_ANGLE_MAX, ArduSub/Parameters.cpp `ANGLE_MAX`, range 1000 8000);
    6. the limits of ArduSub's guided mode (ArduSub/mode_guided.cpp, guided_posvelaccel_control_start:
       the position controller's speed, acceleration and correction limits are AC_WPNav's):
       WPNAV_SPEED 100 (by 1.), WPNAV_SPEED_UP 250, WPNAV_SPEED_DN 150, WPNAV_ACCEL 250,
       WPNAV_ACCEL_Z 100 (libraries/AC_WPNav/AC_WPNav.{h,cpp}); PSC_JERK_XY 5 (AC_PosControl.h
       POSCONTROL_JERK_XY), PSC_JERK_Z 50 (by 1.).

`range` is the `@Range` the source declares (Sub's `@Range{Sub}` where given). Some Sub
defaults lie outside them (FLTE 0 below 1..100, ATC_ACCEL_Y_MAX 110000 above 0..72000,
PSC_VELZ_IMAX 1000 above 1..8, PSC_VELZ_I 0 below 0.02..1): the gain spec's bounds are the
declared range widened to hold the default, and `outside_range` flags exported values outside
the declared range (`sweeps.config.params_file` warns).

Units are ArduPilot's own (cm, cm/s, cm/s², cdeg, deg/s, Hz, "d%" = throttle/1000): a
`.params` file's values are the gains' values, unconverted.

The 4.7 renames (`RENAMES_4_7`): libraries/AC_AttitudeControl/AC_PosControl.cpp
`AC_PosControl::convert_parameters()` ("PARAMETER_CONVERSION - Added: Nov-2024 for 4.7"):
PSC_VELZ_* -> PSC_D_VEL_*, PSC_ACCZ_* -> PSC_D_ACC_*, PSC_VELXY_* -> PSC_NE_VEL_* moved as
they are, except PSC_ACCZ_P/I/D scaled by 0.1 (the loop's units moved from cm to m with the
throttle scale 0.001 folded in), PSC_VELZ_IMAX and PSC_VELXY_IMAX by 0.01 (cm/s² -> m/s²) and
PSC_ACCZ_IMAX by 0.001 (d% -> throttle); PSC_POSZ_P -> PSC_D_POS_P and PSC_POSXY_P ->
PSC_NE_POS_P keep their group index and value (the var_info rename). ATC_* names are unchanged.
"""

from __future__ import annotations

import dataclasses

from ..spec import Gain, GainSpec, gains_class

HOVER = 0.5                   # MOT_THST_HOVER, forced by ArduSub/Parameters.cpp
THROTTLE_CUTOFF_HZ = 2.0      # POSCONTROL_THROTTLE_CUTOFF_FREQ_HZ (AC_PosControl.h): the motors' throttle filter


@dataclasses.dataclass(frozen=True)
class Param:
    """One ArduSub parameter (module notes). `range` = (lo, hi) declared by the source."""
    name: str
    default: float
    range: tuple
    unit: str = ""
    tuned: bool = False
    doc: str = ""
    source: str = ""

    @property
    def bounds(self) -> tuple:
        """The gain spec's bounds: the declared range widened to hold the default."""
        return min(self.range[0], self.default), max(self.range[1], self.default)

    def gain(self) -> Gain:
        lo, hi = self.bounds
        log = self.tuned and self.default > lo
        return Gain(self.name, "scalar", float(self.default), lower=float(lo), upper=float(hi), unit=self.unit,
                    scale="log" if log else "linear", tuned=self.tuned, doc=self.doc)


_ATC = "AC_AttitudeControl.cpp"
_SUB = "AC_AttitudeControl_Sub.h"
_PSC = "AC_PosControl.cpp (APM_BUILD_ArduSub)"
_TAB = "ArduSub/Parameters.cpp defaults_table"
_WPN = "AC_WPNav.cpp/.h defaults"


def _rate(axis, p, i, d, imax, filt, p_hi, i_hi, label):
    n = f"ATC_RAT_{axis}_"
    return (
        Param(n + "P", p, (0.0, p_hi), "", True, f"{label} rate P: thrust per rad/s of rate error", _SUB),
        Param(n + "I", i, (0.0, i_hi), "", True, f"{label} rate I", _SUB),
        Param(n + "D", d, (0.0, 0.02), "", d > 0, f"{label} rate D", _SUB),
        Param(n + "IMAX", imax, (0.0, 1.0), "", False, f"{label} rate integrator limit (thrust)", _SUB),
        Param(n + "FF", 0.0, (0.0, 0.5), "", False, f"{label} rate FF: no effect in Sub (not added to the output)", _SUB),
        Param(n + "FLTT", filt, (1.0, 100.0), "Hz", False, f"{label} rate target filter", _SUB),
        Param(n + "FLTE", 0.0, (1.0, 100.0), "Hz", False, f"{label} rate error filter (0: off)", _SUB),
        Param(n + "FLTD", filt, (1.0, 100.0), "Hz", False, f"{label} rate derivative filter", _SUB),
        Param(n + "PDMX", 0.0, (0.0, 1.0), "", False, f"{label} rate |P + D| limit (0: off)", "AC_PID.cpp"),
    )


PARAMS = (
    Param("ATC_ANG_RLL_P", 6.0, (0.0, 12.0), "1/s", True, "roll angle P (sqrt controller)", _SUB + ", @Range{Sub}"),
    Param("ATC_ANG_PIT_P", 6.0, (0.0, 12.0), "1/s", True, "pitch angle P (sqrt controller)", _SUB + ", @Range{Sub}"),
    Param("ATC_ANG_YAW_P", 6.0, (0.0, 6.0), "1/s", True, "yaw angle P (sqrt controller)", _SUB + ", @Range{Sub}"),
    *_rate("RLL", 0.135, 0.09, 0.0036, 0.444, 30.0, 0.3, 0.5, "roll"),
    *_rate("PIT", 0.135, 0.09, 0.0036, 0.444, 30.0, 0.3, 0.5, "pitch"),
    *_rate("YAW", 0.18, 0.018, 0.0, 0.222, 5.0, 0.5, 0.05, "yaw"),
    Param("ATC_ACCEL_R_MAX", 110000.0, (0.0, 180000.0), "cdeg/s/s", False, "roll acceleration limit (0: off)", _ATC),
    Param("ATC_ACCEL_P_MAX", 110000.0, (0.0, 180000.0), "cdeg/s/s", False, "pitch acceleration limit (0: off)", _ATC),
    Param("ATC_ACCEL_Y_MAX", 110000.0, (0.0, 72000.0), "cdeg/s/s", False, "yaw acceleration limit (0: off)", _TAB),
    Param("ATC_RATE_R_MAX", 0.0, (0.0, 1080.0), "deg/s", False, "roll rate limit (0: off)", _ATC),
    Param("ATC_RATE_P_MAX", 0.0, (0.0, 1080.0), "deg/s", False, "pitch rate limit (0: off)", _ATC),
    Param("ATC_RATE_Y_MAX", 180.0, (0.0, 1080.0), "deg/s", False, "yaw rate limit (0: off)", _TAB),
    Param("ATC_RATE_FF_ENAB", 1.0, (0.0, 1.0), "", False, "1: input shaping and rate feed-forward, 0: off", _ATC),
    Param("ATC_INPUT_TC", 0.15, (0.0, 1.0), "s", True, "attitude input time constant", _ATC),
    Param("ANGLE_MAX", 3000.0, (1000.0, 8000.0), "cdeg", False, "lean-angle equivalent of full forward/lateral effort",
          "ArduSub/Parameters.cpp"),
    Param("PSC_ANGLE_MAX", 0.0, (0.0, 45.0), "deg", False, "position controller lean limit (0: ANGLE_MAX)", _PSC),
    Param("PSC_POSZ_P", 3.0, (1.0, 3.0), "1/s", True, "depth position P (sqrt controller)", _PSC),
    Param("PSC_VELZ_P", 8.0, (1.0, 8.0), "1/s", True, "depth velocity P", _PSC),
    Param("PSC_VELZ_I", 0.0, (0.02, 1.0), "1/s/s", False, "depth velocity I", _PSC),
    Param("PSC_VELZ_D", 0.0, (0.0, 1.0), "", False, "depth velocity D", _PSC),
    Param("PSC_VELZ_IMAX", 1000.0, (1.0, 8.0), "cm/s/s", False, "depth velocity integrator limit", _PSC),
    Param("PSC_VELZ_FF", 0.0, (0.0, 1.0), "1/s", False, "depth velocity feed-forward", _PSC),
    Param("PSC_VELZ_FLTE", 5.0, (0.0, 100.0), "Hz", False, "depth velocity error filter", _PSC),
    Param("PSC_VELZ_FLTD", 5.0, (0.0, 100.0), "Hz", False, "depth velocity derivative filter", _PSC),
    Param("PSC_ACCZ_P", 0.5, (0.2, 1.5), "d%/(cm/s/s)", True, "vertical acceleration P (throttle x 1000)", _PSC),
    Param("PSC_ACCZ_I", 0.1, (0.0, 3.0), "d%/(cm/s)", True, "vertical acceleration I (the depth integrator)", _PSC),
    Param("PSC_ACCZ_D", 0.0, (0.0, 0.4), "", False, "vertical acceleration D", _PSC),
    Param("PSC_ACCZ_IMAX", 100.0, (0.0, 1000.0), "d%", False,
          "vertical acceleration integrator limit (raised to 1000 x hover = 500 by the controller)", _PSC),
    Param("PSC_ACCZ_FF", 0.0, (0.0, 0.5), "", False, "vertical acceleration feed-forward", _PSC),
    Param("PSC_ACCZ_FLTT", 0.0, (1.0, 50.0), "Hz", False, "vertical acceleration target filter (0: off)", _PSC),
    Param("PSC_ACCZ_FLTE", 20.0, (1.0, 100.0), "Hz", False, "vertical acceleration error filter", _PSC),
    Param("PSC_ACCZ_FLTD", 0.0, (1.0, 100.0), "Hz", False, "vertical acceleration derivative filter (0: off)", _PSC),
    Param("PSC_POSXY_P", 1.0, (0.5, 2.0), "1/s", True, "horizontal position P (sqrt controller)", _PSC),
    Param("PSC_VELXY_P", 6.0, (0.1, 6.0), "1/s", True, "horizontal velocity P", _TAB),
    Param("PSC_VELXY_I", 0.5, (0.02, 1.0), "1/s/s", True, "horizontal velocity I", _PSC),
    Param("PSC_VELXY_D", 0.0, (0.0, 1.0), "", False, "horizontal velocity D", _PSC),
    Param("PSC_VELXY_IMAX", 1000.0, (0.0, 4500.0), "cm/s/s", False, "horizontal velocity integrator limit", _PSC),
    Param("PSC_VELXY_FF", 0.0, (0.0, 6.0), "", False, "horizontal velocity feed-forward", _PSC),
    Param("PSC_VELXY_FLTE", 5.0, (0.0, 100.0), "Hz", False, "horizontal velocity error filter", _PSC),
    Param("PSC_VELXY_FLTD", 5.0, (0.0, 100.0), "Hz", False, "horizontal velocity derivative filter", _PSC),
    Param("PSC_JERK_XY", 5.0, (1.0, 20.0), "m/s/s/s", False, "jerk limit of the horizontal target shaping", _PSC),
    Param("PSC_JERK_Z", 50.0, (5.0, 50.0), "m/s/s/s", False, "jerk limit of the vertical target shaping", _TAB),
    Param("WPNAV_SPEED", 100.0, (10.0, 2000.0), "cm/s", False, "horizontal speed limit of the shaped target",
          _TAB),
    Param("WPNAV_SPEED_UP", 250.0, (10.0, 1000.0), "cm/s", False, "ascent speed limit of the shaped target",
          _WPN),
    Param("WPNAV_SPEED_DN", 150.0, (10.0, 500.0), "cm/s", False, "descent speed limit of the shaped target",
          _WPN),
    Param("WPNAV_ACCEL", 250.0, (50.0, 500.0), "cm/s/s", False,
          "horizontal acceleration limit (target shaping and the position sqrt controller)", _WPN),
    Param("WPNAV_ACCEL_Z", 100.0, (50.0, 500.0), "cm/s/s", False,
          "vertical acceleration limit (target shaping and the depth sqrt controller)", _WPN),
    Param("MOT_PWM_MIN", 1100.0, (0.0, 2000.0), "PWM", False, "lowest ESC pulse", _TAB),
    Param("MOT_PWM_MAX", 1900.0, (0.0, 2200.0), "PWM", False, "highest ESC pulse", _TAB),
)

BY_NAME = {p.name: p for p in PARAMS}
NAMES = tuple(p.name for p in PARAMS)
TUNED = tuple(p.name for p in PARAMS if p.tuned)

SPEC = GainSpec(tuple(p.gain() for p in PARAMS), cls=gains_class(NAMES, "ArduSubGains"))


def outside_range(name: str, value: float) -> bool:
    """Whether `value` lies outside the range the source declares for `name`."""
    lo, hi = BY_NAME[name].range
    return not (lo <= value <= hi)


# (4.5 name) -> (4.7 name, factor): value_4_7 = factor * value_4_5 (module notes for the source)
RENAMES_4_7 = {
    "PSC_POSZ_P": ("PSC_D_POS_P", 1.0),
    "PSC_POSXY_P": ("PSC_NE_POS_P", 1.0),
    "PSC_VELZ_P": ("PSC_D_VEL_P", 1.0),
    "PSC_VELZ_I": ("PSC_D_VEL_I", 1.0),
    "PSC_VELZ_D": ("PSC_D_VEL_D", 1.0),
    "PSC_VELZ_FLTE": ("PSC_D_VEL_FLTE", 1.0),
    "PSC_VELZ_FLTD": ("PSC_D_VEL_FLTD", 1.0),
    "PSC_VELZ_FF": ("PSC_D_VEL_FF", 1.0),
    "PSC_VELZ_IMAX": ("PSC_D_VEL_IMAX", 0.01),
    "PSC_ACCZ_P": ("PSC_D_ACC_P", 0.1),
    "PSC_ACCZ_I": ("PSC_D_ACC_I", 0.1),
    "PSC_ACCZ_D": ("PSC_D_ACC_D", 0.1),
    "PSC_ACCZ_IMAX": ("PSC_D_ACC_IMAX", 0.001),
    "PSC_ACCZ_FF": ("PSC_D_ACC_FF", 1.0),
    "PSC_ACCZ_FLTT": ("PSC_D_ACC_FLTT", 1.0),
    "PSC_ACCZ_FLTE": ("PSC_D_ACC_FLTE", 1.0),
    "PSC_ACCZ_FLTD": ("PSC_D_ACC_FLTD", 1.0),
    "PSC_VELXY_P": ("PSC_NE_VEL_P", 1.0),
    "PSC_VELXY_I": ("PSC_NE_VEL_I", 1.0),
    "PSC_VELXY_D": ("PSC_NE_VEL_D", 1.0),
    "PSC_VELXY_FLTE": ("PSC_NE_VEL_FLTE", 1.0),
    "PSC_VELXY_FLTD": ("PSC_NE_VEL_FLTD", 1.0),
    "PSC_VELXY_FF": ("PSC_NE_VEL_FF", 1.0),
    "PSC_VELXY_IMAX": ("PSC_NE_VEL_IMAX", 0.01),
}
FROM_4_7 = {new: (old, factor) for old, (new, factor) in RENAMES_4_7.items()}
FIRMWARES = ("4.5", "4.7")


def to_firmware(name: str, value: float, firmware: str = "4.5") -> tuple:
    """(name, value) as firmware `firmware` stores it (4.5: unchanged)."""
    if firmware == "4.7" and name in RENAMES_4_7:
        new, factor = RENAMES_4_7[name]
        return new, factor * value
    return name, value


def from_firmware(name: str, value: float) -> tuple:
    """(4.5 name, 4.5 value) of a name as either firmware writes it (a 4.7 name is converted back)."""
    if name in FROM_4_7:
        old, factor = FROM_4_7[name]
        return old, value / factor
    return name, value


