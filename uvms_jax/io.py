"""Model files: presets (TOML data in `uvms_jax/presets/`) -> `Model`.

A model file has four tables (SI units, body frames FRD, NED inertial frame)::

    [model]    name, rho, gravity, coulomb_width
    [vehicle]  mass, com, inertia_origin | inertia_com, weight (optional, default m g),
               buoyancy [N] | volume [m^3], cob, added_mass (6x6 about the origin of B,
               or a list of 6 diagonal entries given at `added_mass_point`),
               damping_linear, damping_quadratic (6x6 or 6 diagonal entries, about the
               origin or given at `damping_point`), tau_max (6),
               actuator_time_constant [s] (scalar or 6, X Y Z K M N; only without thrusters)
    [vehicle.thrusters] (optional)  positions (m x 3), directions (m x 3), f_min, f_max [N],
               time_constant [s], deadband [N] (scalar or one per thruster; default 0)
    [arm]      kinematics = "dh" | "urdf", base_xyz, base_rpy (frame 0 in B),
               tool_xyz, tool_rpy | tool_R (urdf only: end-effector frame in the last link),
               motor_time_constant [s] (scalar or one per joint; default 0)
    [[arm.link]] one per joint, base to tip:
        dh:   a, alpha, d, theta_offset       (standard DH, θ_i = q_i + theta_offset;
              link data in DH frame i, points measured from origin i−1, as Simurv)
        urdf: origin_xyz, origin_rpy | origin_R, axis  (joint origin in the parent link frame;
              link frames are re-oriented at load so that every axis is +z: the canonical
              link frame is the URDF one times R_a, R_a e_z = axis)
        mass, com, inertia (3x3 or 3 diagonal, about the COM), volume, cob,
        added_mass_linear (3), added_mass_angular (3) (diagonal, at the COM, link axes)
        or added_mass (6x6 about the link origin), drag_linear (3), drag_quadratic (3),
        drag_quadratic_norm, drag_point (default: the COM), friction_viscous,
        friction_coulomb, tau_max, q0

Actuator dynamics (`Actuators`, `uvms_jax.actuators`; T = 0: none): over a plant step h
with a constant command c the actual force follows f <- c + (f - c) exp(-h/T), per
thruster, per wrench component (no thrusters) or per joint motor; a thrust command
|c| < deadband gives 0 (0 <= deadband < max(|f_min|, |f_max|)).

Every error is a `ModelError` with one line naming the file, table and field (it and the
typed table access live in `uvms_jax.model_table`; import it from here or `uvms_jax`).
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from .files import read_text, read_toml  # noqa: F401  (re-exported: the readers of every input file)
from .model_table import NOTES, ModelError, _check_inertia, _check_spd, _Table, unknown_key  # ModelError: re-exported
from .types import Actuators, Arm, Model, Vehicle

PRESETS = ("phoenix_smart3s", "romeo_maris", "bluerov2_heavy_alpha5")
DEFAULT_PRESET = "phoenix_smart3s"

# the keys of each table of a model file (any other is an error; `notes` is allowed in all)
TABLES = ("model", "vehicle", "arm")
MODEL_KEYS = ("name", "base", "rho", "gravity", "coulomb_width")
VEHICLE_KEYS = ("mass", "com", "inertia_com", "inertia_origin", "weight", "buoyancy", "volume", "cob",
                "added_mass", "added_mass_point", "damping_linear", "damping_quadratic", "damping_point",
                "tau_max", "actuator_time_constant", "thrusters")
THRUSTER_KEYS = ("positions", "directions", "f_min", "f_max", "time_constant", "deadband")
ARM_KEYS = ("kinematics", "base_xyz", "base_rpy", "tool_xyz", "tool_rpy", "tool_R", "motor_time_constant", "link")
JOINT_KEYS = {"dh": ("a", "alpha", "d", "theta_offset"), "urdf": ("origin_xyz", "origin_rpy", "origin_R", "axis")}
LINK_KEYS = ("mass", "com", "inertia", "volume", "cob", "added_mass", "added_mass_linear", "added_mass_angular",
             "drag_linear", "drag_quadratic", "drag_quadratic_norm", "drag_point", "friction_viscous",
             "friction_coulomb", "tau_max", "q0")
_URDF_TOOL = ("tool_xyz", "tool_rpy", "tool_R")      # a dh arm's tool is its last DH frame


def _leaf(x):
    """A strongly typed float array leaf (float64 data; float32 when x64 is off). Python
    scalars would give weakly typed leaves, and a later strongly typed replacement would
    then retrace every jitted function."""
    return jnp.asarray(np.asarray(x, dtype=np.float64))


# --- small numpy helpers (load time only) ---------------------------------------

def _skew(a):
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]], dtype=float)


def _rpy(rpy):
    r, p, y = rpy
    cx, sx, cy, sy, cz, sz = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _z_to(axis):
    """A rotation R_a with R_a e_z = axis (unit): identity for +z, Rx(pi) for -z, else the
    shortest rotation (Rodrigues about e_z x axis)."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(axis @ z)
    if c > 1 - 1e-15:
        return np.eye(3)
    if c < -1 + 1e-15:
        return _rot_x(math.pi)
    k = np.cross(z, axis)
    s = np.linalg.norm(k)
    K = _skew(k / s)
    return np.eye(3) + s * K + (1 - c) * K @ K


def _rotation(t, key_R, key_rpy):
    """A rotation given as a matrix `key_R` (checked orthonormal) or as URDF rpy `key_rpy`."""
    if t.has(key_R):
        if t.has(key_rpy):
            raise ModelError(f"{t.where}: give {key_R} or {key_rpy}, not both")
        R = t.array(key_R, [(3, 3)])
        if not (np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0):
            t._fail(key_R, "is not a rotation matrix")
        return R
    return _rpy(t.array(key_rpy, [(3,)], default=np.zeros(3)))


def _rot_x(a):
    return _rpy((a, 0.0, 0.0))


def _rot_z(a):
    return _rpy((0.0, 0.0, a))


def shift_spatial(I6, R, p):
    """6x6 inertia-like matrix given at a frame (R, p) relative to the target frame ->
    about the target origin, target axes (X^T I X, Fossen order)."""
    X = np.zeros((6, 6))
    X[:3, :3] = R.T
    X[:3, 3:] = -R.T @ _skew(p)
    X[3:, 3:] = R.T
    return X.T @ I6 @ X


def _merge_bodies(parts):
    """Combine (mass, com, inertia about COM) in one frame -> one body (parallel axes)."""
    if len(parts) == 1:
        return parts[0]
    m = sum(p[0] for p in parts)
    if m <= 0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    c = sum(p[0] * p[1] for p in parts) / m
    I = np.zeros((3, 3))
    for mi, ci, Ii in parts:
        S = _skew(ci - c)
        I += Ii - mi * S @ S
    return m, c, I


# --- model building -------------------------------------------------------------

def _merge(base: dict, over: dict) -> dict:
    """`over` merged into `base`: tables key by key (recursively), any other value (arrays of
    tables such as [[arm.link]] included) replaces the base's."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(base[k], v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return out


def _with_base(spec: dict, source: str) -> dict:
    """The spec of a model file that names a preset as `[model] base`: the preset's data with
    the file's tables merged over it (`_merge`); the name defaults to the file's, not the
    preset's. Other specs as they are."""
    m = spec.get("model", {})
    if not isinstance(m, dict) or "base" not in m:
        return spec
    base = m["base"]
    if base not in PRESETS:
        raise ModelError(f"{source}: [model].base: unknown preset {base!r} (choose from {', '.join(PRESETS)})")
    own = {k: v for k, v in m.items() if k != "base"}
    own.setdefault("name", Path(source).stem)
    return _merge(preset_spec(base), {**spec, "model": own})


def build_model(spec: dict, source: str = "model") -> Model:
    """A `Model` from a parsed model file (a dict as `tomllib` returns it); a file with
    `[model] base = "PRESET"` holds only what it changes of that preset."""
    spec = _with_base(spec, source)
    top = _Table(spec, source)
    for key in spec:
        if key not in TABLES + (NOTES,):
            raise unknown_key(source, key, TABLES, table=True)
    m = _Table(spec.get("model", {}), f"{source}: [model]", MODEL_KEYS)
    rho = m.number("rho", 1000.0, positive=True)
    gravity = m.number("gravity", 9.81, nonneg=True)
    coulomb_width = m.number("coulomb_width", 0.01, positive=True)
    name = str(spec.get("model", {}).get("name", Path(source).stem))
    if not top.has("vehicle"):
        raise ModelError(f"{source}: missing table [vehicle]")
    vt = _Table(spec["vehicle"], f"{source}: [vehicle]", VEHICLE_KEYS)
    vehicle, tau_v = _build_vehicle(vt, rho, gravity)
    allocation, f_min, f_max, deadband, time_constant = _build_thrusters(vt)
    arm, tau_q, motor_tc = _build_arm(spec.get("arm", {}), source)
    n = arm.mass.shape[0]
    actuators = Actuators(tau_max=_leaf(np.concatenate([tau_v, tau_q])),
                          allocation=_leaf(allocation), f_min=_leaf(f_min), f_max=_leaf(f_max),
                          deadband=_leaf(deadband), time_constant=_leaf(time_constant),
                          motor_time_constant=_leaf(motor_tc))
    return Model(vehicle=vehicle, arm=arm, actuators=actuators, rho=_leaf(rho),
                 gravity=_leaf(gravity), coulomb_width=_leaf(coulomb_width),
                 name=name, n_joints=n, wet=True, joint_axes_z=True)


def _build_vehicle(t: _Table, rho, gravity):
    mass = t.number("mass", positive=True)
    com = t.array("com", [(3,)], default=np.zeros(3))
    if t.has("inertia_com") == t.has("inertia_origin"):
        raise ModelError(f"{t.where}: give exactly one of inertia_com, inertia_origin")
    if t.has("inertia_com"):
        I_c = t.inertia("inertia_com")
    else:
        I_o = t.inertia("inertia_origin")
        S = _skew(com)
        I_c = I_o + mass * S @ S          # parallel axes: I_o = I_c − m S(r_g)^2
        _check_inertia(I_c, f"{t.where}.inertia_origin (about the COM)")
    weight = t.number("weight", mass * gravity, nonneg=True)
    if t.has("buoyancy") and t.has("volume"):
        raise ModelError(f"{t.where}: give buoyancy or volume, not both")
    if t.has("volume"):
        volume = t.number("volume", nonneg=True)
    else:
        buoy = t.number("buoyancy", 0.0, nonneg=True)
        volume = buoy / (rho * gravity) if gravity > 0 else 0.0
    cob = t.array("cob", [(3,)], default=np.zeros(3))

    def at_point(key, point_key):
        M = t.matrix6(key)
        if t.has(point_key):
            p = t.array(point_key, [(3,)])
            M = shift_spatial(M, np.eye(3), p)
        _check_spd(0.5 * (M + M.T) if key != "added_mass" else M, f"{t.where}.{key}")
        return M

    M_A = at_point("added_mass", "added_mass_point")
    D_L = at_point("damping_linear", "damping_point")
    D_Q = t.matrix6("damping_quadratic")
    if t.has("damping_point"):
        D_Q = shift_spatial(D_Q, np.eye(3), t.array("damping_point", [(3,)]))
    tau_v = t.array("tau_max", [(6,)], default=np.full(6, np.inf))
    if np.any(tau_v <= 0):
        raise ModelError(f"{t.where}.tau_max: entries must be > 0")

    vehicle = Vehicle(mass=_leaf(mass), com=_leaf(com), inertia=_leaf(I_c),
                      added_mass=_leaf(M_A), damping_linear=_leaf(D_L),
                      damping_quadratic=_leaf(D_Q), weight=_leaf(weight),
                      volume=_leaf(volume), cob=_leaf(cob))
    return vehicle, tau_v


def _build_thrusters(t: _Table):
    """The actuators of the vehicle: (allocation (6, m), f_min, f_max, deadband (m,),
    time_constant (k,)) from [vehicle.thrusters], k = m; without thrusters m = 0 and the
    lag is per wrench component, [vehicle] actuator_time_constant (k = 6)."""
    if not t.has("thrusters"):
        tc = t.vector("actuator_time_constant", 6, "one per wrench component X Y Z K M N")
        return np.zeros((6, 0)), np.zeros(0), np.zeros(0), np.zeros(0), tc
    if t.has("actuator_time_constant"):
        t._fail("actuator_time_constant", "this model has thrusters: give their lag as "
                "[vehicle.thrusters] time_constant (one per thruster)")
    th = _Table(t.data["thrusters"], f"{t.where}.thrusters", THRUSTER_KEYS)
    pos = th.array("positions", [(len(th.data.get("positions", [])), 3)])
    m_thr = pos.shape[0]
    if m_thr == 0:
        raise ModelError(f"{th.where}.positions: needs at least one thruster")
    dirs = th.array("directions", [(m_thr, 3)])
    norms = np.linalg.norm(dirs, axis=1)
    if np.any(norms <= 0):
        raise ModelError(f"{th.where}.directions: zero direction vector")
    dirs = dirs / norms[:, None]
    allocation = np.concatenate([dirs.T, np.cross(pos, dirs).T], axis=0)   # column j: [d_j; r_j × d_j]
    f_min = th.array("f_min", [(m_thr,)])
    f_max = th.array("f_max", [(m_thr,)])
    if np.any(f_min >= f_max):
        raise ModelError(f"{th.where}: f_min must be < f_max for every thruster")
    time_constant = th.vector("time_constant", m_thr, "one per thruster")
    deadband = th.vector("deadband", m_thr, "one per thruster")
    reach = np.maximum(np.abs(f_min), np.abs(f_max))
    if np.any(deadband >= reach):
        j = int(np.argmax(deadband >= reach))
        th._fail("deadband", f"must be < max(|f_min|, |f_max|) = {reach[j]:g} N (thruster {j + 1} would "
                 f"never thrust), got {deadband[j]:g}")
    return allocation, f_min, f_max, deadband, time_constant


_ARM_ROW_SHAPES = {"joint_R": (3, 3), "joint_p": (3,), "axis": (3,), "mass": (), "com": (3,),
                   "inertia": (3, 3), "volume": (), "cob": (3,), "added_mass": (6, 6),
                   "drag_linear": (3,), "drag_quadratic": (3,), "drag_quadratic_norm": (),
                   "drag_point": (3,), "friction_viscous": (), "friction_coulomb": (), "q0": ()}


def _dh_joint(L: _Table, prev_R, prev_p):
    """Joint i of a DH arm: (joint_R, joint_p, axis) in the previous link frame, R_li (DH
    frame i axes in link-frame coordinates) and the fixed part (R, p) before the next joint."""
    a, alpha = L.number("a", 0.0), L.number("alpha", 0.0)
    d, off = L.number("d", 0.0), L.number("theta_offset", 0.0)
    jR, jp, axis = prev_R @ _rot_z(off), prev_p, np.array([0.0, 0.0, 1.0])
    R_li = _rot_x(alpha)                   # DH frame i axes in link-frame coordinates
    return jR, jp, axis, R_li, (R_li, np.array([a, 0.0, d]))


def _urdf_joint(L: _Table, i, base_R, base_p, R_prev_a):
    """Joint i of a URDF arm: (joint_R, joint_p, axis = +z) in the previous canonical link
    frame (frame 0 in B for i = 0), R_li (URDF link-frame data -> canonical frame) and R_a
    (canonical link frame L' = L R_a, R_a e_z = the file's axis)."""
    jR = _rotation(L, "origin_R", "origin_rpy")
    jp = L.array("origin_xyz", [(3,)], default=np.zeros(3))
    if i == 0:
        jR, jp = base_R @ jR, base_p + base_R @ jp
    else:                                  # parent given in its URDF frame L_{i-1}
        jR, jp = R_prev_a.T @ jR, R_prev_a.T @ jp
    axis = L.array("axis", [(3,)], default=[0.0, 0.0, 1.0])
    nrm = np.linalg.norm(axis)
    if nrm <= 0:
        L._fail("axis", "zero axis")
    # canonical link frame L' = L R_a with R_a e_z = axis, so every joint turns about +z
    R_a = _z_to(axis / nrm)
    jR = jR @ R_a
    R_li = R_a.T                           # URDF link-frame data -> canonical frame
    return jR, jp, np.array([0.0, 0.0, 1.0]), R_li, R_a


def _link_rows(L: _Table, R_li):
    """The body data of one link in its canonical frame (R_li: file axes -> link axes) as
    {Arm field: value} (mass () .. q0 ()), and its tau_max."""
    mass = L.number("mass", positive=True)
    com = R_li @ L.array("com", [(3,)])
    I = R_li @ L.inertia("inertia") @ R_li.T
    I = 0.5 * (I + I.T)                        # R I R^T, symmetric to the last bit
    vol = L.number("volume", 0.0, nonneg=True)
    cob = R_li @ L.array("cob", [(3,)], default=L.data.get("com", np.zeros(3)))
    if L.has("added_mass"):   # 6x6 about the link origin (dh: in DH frame i axes)
        M_A = shift_spatial(L.matrix6("added_mass"), R_li, np.zeros(3))
    else:
        A6 = np.diag(np.concatenate([L.array("added_mass_linear", [(3,)], default=np.zeros(3), nonneg=True),
                                     L.array("added_mass_angular", [(3,)], default=np.zeros(3), nonneg=True)]))
        M_A = shift_spatial(A6, R_li, com)
    _check_spd(M_A, f"{L.where}.added_mass")
    row = {"mass": mass, "com": com, "inertia": I, "volume": vol, "cob": cob, "added_mass": M_A}
    # per-axis drag coefficients follow the axes through |R| (exact for the axis
    # permutations of DH alphas of 0, ±pi/2, pi and of URDF axes along ±x, ±y, ±z)
    row["drag_linear"] = np.abs(R_li) @ L.array("drag_linear", [(3,)], default=np.zeros(3), nonneg=True)
    row["drag_quadratic"] = np.abs(R_li) @ L.array("drag_quadratic", [(3,)], default=np.zeros(3), nonneg=True)
    row["drag_quadratic_norm"] = L.number("drag_quadratic_norm", 0.0, nonneg=True)
    row["drag_point"] = R_li @ L.array("drag_point", [(3,)], default=L.data.get("com", np.zeros(3)))
    row["friction_viscous"] = L.number("friction_viscous", 0.0, nonneg=True)
    row["friction_coulomb"] = L.number("friction_coulomb", 0.0, nonneg=True)
    row["q0"] = L.number("q0", 0.0)
    return row, L.number("tau_max", math.inf, positive=True)


def _build_arm(arm_spec, source):
    """The `Arm` of an [arm] table (links base to tip, every joint about +z of its canonical
    link frame), the joint torque limits tau_max (n,) and the motor time constants (n,)."""
    where = f"{source}: [arm]"
    if not isinstance(arm_spec, dict):
        raise ModelError(f"{where}: expected a table")
    kin = arm_spec.get("kinematics", "dh")
    if kin not in JOINT_KEYS:
        raise ModelError(f"{where}.kinematics: unknown kinematics {kin!r} (expected 'dh' or 'urdf')")
    other = "urdf" if kin == "dh" else "dh"
    t = _Table(arm_spec, where, ARM_KEYS,
               {k: "only with kinematics = \"urdf\" (a dh arm's tool is its last DH frame)" for k in _URDF_TOOL}
               if kin == "dh" else None)
    links = arm_spec.get("link", [])
    if not isinstance(links, list):
        raise ModelError(f"{t.where}.link: expected an array of tables [[arm.link]]")
    base_R = _rpy(t.array("base_rpy", [(3,)], default=np.zeros(3)))
    base_p = t.array("base_xyz", [(3,)], default=np.zeros(3))
    rows = {k: [] for k in _ARM_ROW_SHAPES}
    tau_q = []
    prev = (base_R, base_p)                  # fixed part before the next joint's rotation (dh)
    R_prev_a = np.eye(3)
    for i, spec in enumerate(links):
        L = _Table(spec, f"{t.where}.link[{i}]", JOINT_KEYS[kin] + LINK_KEYS,
                   {k: f"a key of kinematics = \"{other}\" links (this arm is {kin!r})" for k in JOINT_KEYS[other]})
        if kin == "dh":
            jR, jp, axis, R_li, prev = _dh_joint(L, *prev)
        else:
            jR, jp, axis, R_li, R_prev_a = _urdf_joint(L, i, base_R, base_p, R_prev_a)
        body, tau_max = _link_rows(L, R_li)
        for k, v in dict(joint_R=jR, joint_p=jp, axis=axis, **body).items():
            rows[k].append(v)
        tau_q.append(tau_max)
    if kin == "dh":
        tool_R, tool_p = prev
    else:
        tool_R = R_prev_a.T @ _rotation(t, "tool_R", "tool_rpy")
        tool_p = R_prev_a.T @ t.array("tool_xyz", [(3,)], default=np.zeros(3))
    n = len(links)
    leaves = {k: _leaf(np.array(v, dtype=float) if n else np.zeros((0,) + _ARM_ROW_SHAPES[k]))
              for k, v in rows.items()}
    arm = Arm(**leaves, tool_R=_leaf(tool_R), tool_p=_leaf(tool_p))
    motor_tc = t.vector("motor_time_constant", n, "one per joint")
    return arm, np.array(tau_q, dtype=float), motor_tc


def q0_of(spec: dict):
    """Initial joint angles [rad] named by the model file (`q0` per link, default 0); the
    built model carries them as `Arm.q0`."""
    return np.array([float(l.get("q0", 0.0)) for l in spec.get("arm", {}).get("link", [])])


# --- loading --------------------------------------------------------------------

def preset_spec(name: str) -> dict:
    """The parsed data file of a preset."""
    if name not in PRESETS:
        raise ModelError(f"unknown preset {name!r} (choose from {', '.join(PRESETS)})")
    text = resources.files("uvms_jax.presets").joinpath(f"{name}.toml").read_text()
    return tomllib.loads(text)


def load_preset(name: str = DEFAULT_PRESET) -> Model:
    """One of the shipped models: phoenix_smart3s (default), romeo_maris, bluerov2_heavy_alpha5."""
    return build_model(preset_spec(name), source=f"preset {name}")


def load_model_file(path) -> Model:
    """A model from a TOML model file (the preset format)."""
    return build_model(read_toml(path), source=str(path))
