"""URDF import of a UVMS `Model` (rigid bodies as URDF, hydrodynamics as an extension);
`uvms_jax.urdf_export` writes the same format (docs/formats.md#urdf is the reference).

Rigid bodies and kinematics are plain URDF: the root link is the vehicle body B (its 6-DOF
base implicit), then a serial chain of revolute (or continuous) joints ``joint_1..joint_n``
with links ``link_1..link_n``; fixed joints are merged into their moving parent, and a fixed
chain after the last moving joint gives the tool frame (``end_effector`` on export). Joint
friction is ``<dynamics damping=f_v friction=f_c>``; the torque limit ``<limit effort>``
(``1e9``: unlimited; position and velocity limits are placeholders: the model has none).

Hydrodynamics live in top-level elements of the namespace ``uvms`` (`NS`, ignored by other
URDF parsers) whose attribute and child-element names are the TOML keys of `io`
(whitespace-separated numbers, 6x6 matrices row-major; motor_time_constant one attribute
per link's element). ``uvms:origin`` repeats a joint origin's rotation exactly (an rpy rounds
it to ~1e-16): the loader takes it after checking the two agree (`EXACT_ORIGIN_TOL`).

`load_urdf(path, hydro=...)` also takes the hydrodynamics as a dict or TOML side file in the
layout of the preset files ([model], [vehicle], [[arm.link]] one per moving joint); its keys
override the extension elements. Without either the model is "dry-ish": no added mass, drag
or buoyancy (the rigid bodies still weigh m g).
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from .io import (JOINT_KEYS, LINK_KEYS, THRUSTER_KEYS, VEHICLE_KEYS, ModelError, _check_inertia, _merge_bodies, _rpy,
                 build_model, read_text, read_toml, shift_spatial)
from .model_table import NOTES, check_keys, closest, unknown_key
from .types import Model

NS = "https://github.com/uvms-jax/urdf-hydrodynamics"
EFFORT_UNLIMITED = 1e9        # <limit effort> written for an infinite tau_max
EXACT_ORIGIN_TOL = 1e-12      # uvms:origin R vs the rotation of the joint's rpy (max entry)
TOOL_NAMES = ("end_effector", "tool", "tool0", "ee", "ee_link", "tcp")
_VEHICLE_HYDRO = ("weight", "buoyancy", "volume", "cob", "added_mass", "added_mass_point", "damping_linear",
                  "damping_quadratic", "damping_point", "tau_max", "actuator_time_constant", "thrusters")
_LINK_HYDRO = ("volume", "cob", "added_mass", "added_mass_linear", "added_mass_angular",
               "drag_linear", "drag_quadratic", "drag_quadratic_norm", "drag_point",
               "friction_viscous", "friction_coulomb", "tau_max", "q0")
_VEHICLE_ELEMENTS = ("added_mass", "damping_linear", "damping_quadratic", "thrusters")
_MOTOR_LAG = "motor_time_constant"    # per link in uvms:hydrodynamics; [arm] in the TOML layout
_MODEL_KEYS = ("name", "rho", "gravity", "coulomb_width")
_ELEMENTS = ("model", "origin", "hydrodynamics")
_RIGID = VEHICLE_KEYS + LINK_KEYS + JOINT_KEYS["dh"] + JOINT_KEYS["urdf"]    # model-file keys the URDF gives


# --- import: parsing helpers --------------------------------------------------

class _Src:
    def __init__(self, name):
        self.name = name

    def fail(self, where, msg):
        raise ModelError(f"{self.name}: {where}: {msg}")

    def floats(self, el, attr, where, n=None, default=None):
        s = el.get(attr) if attr is not None else el.text
        if s is None:
            if default is None:
                self.fail(where, f"missing attribute {attr!r}" if attr else "missing values")
            return np.array(default, dtype=float)
        try:
            x = np.array([float(t) for t in s.split()], dtype=float)
        except ValueError:
            self.fail(where, f"{attr or 'text'}={s.strip()!r} is not a list of numbers")
        if n is not None and x.size != n:
            self.fail(where, f"{attr or 'text'} needs {n} number(s), got {x.size}")
        if np.any(np.isnan(x)) or (attr not in ("tau_max", "effort") and not np.all(np.isfinite(x))):
            self.fail(where, f"{attr or 'text'} contains a non-finite value")
        return x


def _origin(src, el, where, exact=None):
    """(R, p) of the <origin> of `el`; R from `exact` (uvms:origin by joint name) when given
    there, after checking that it is the rotation of the rpy (to EXACT_ORIGIN_TOL)."""
    o = el.find("origin")
    R, p = np.eye(3), np.zeros(3)
    if o is not None:
        R = _rpy(src.floats(o, "rpy", f"{where} <origin>", 3, [0, 0, 0]))
        p = src.floats(o, "xyz", f"{where} <origin>", 3, [0, 0, 0])
    name = el.get("name")
    if exact is not None and name in exact:
        err = float(np.max(np.abs(exact[name] - R)))
        if not err <= EXACT_ORIGIN_TOL:
            src.fail(f"<uvms:origin joint={name!r}>", f"R differs from the rotation of the joint's <origin rpy> "
                     f"by {err:.3g} (edit both, or delete the uvms:origin element)")
        R = exact[name]
    return R, p


def _exact_origins(src, root):
    """{joint name: R (3x3)} of the uvms:origin elements: the exact rotation of a joint's
    <origin>, which its rpy (what other parsers read) gives only to ~1e-16."""
    joints = {j.get("name") for j in root.findall("joint")}
    out = {}
    for el in root.findall(f"{{{NS}}}origin"):
        name = el.get("joint")
        where = f"<uvms:origin joint={name!r}>"
        if name not in joints:
            src.fail(where, f"joint {name!r} is not defined" if name else "missing attribute 'joint'")
        if name in out:
            src.fail(where, "duplicate element")
        _attributes(src, el, where, ("joint", "R"))
        out[name] = src.floats(el, "R", where, 9).reshape(3, 3)
    return out


def _link_inertial(src, link):
    """(mass, com, inertia about the COM) of one <link> in its own frame; None if no <inertial>."""
    where = f"<link name={link.get('name')!r}> <inertial>"
    el = link.find("inertial")
    if el is None:
        return None
    m_el = el.find("mass")
    if m_el is None:
        src.fail(where, "missing <mass>")
    mass = float(src.floats(m_el, "value", f"{where} <mass>", 1)[0])
    if mass < 0:
        src.fail(where, f"mass must be > 0, got {mass!r}")
    R, com = _origin(src, el, where)
    i_el = el.find("inertia")
    if i_el is None:
        src.fail(where, "missing <inertia>")
    c = {k: float(src.floats(i_el, k, f"{where} <inertia>", 1)[0])
         for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    I = np.array([[c["ixx"], c["ixy"], c["ixz"]], [c["ixy"], c["iyy"], c["iyz"]],
                  [c["ixz"], c["iyz"], c["izz"]]])
    if mass > 0:
        _check_inertia(I, f"{src.name}: {where}")
    return mass, com, R @ I @ R.T


def _ext_values(src, el, where, vehicle):
    """The TOML-layout dict of one uvms:hydrodynamics element."""
    out = {}
    own = tuple(k for k in _VEHICLE_HYDRO if k != "thrusters") if vehicle else _LINK_HYDRO + (_MOTOR_LAG,)
    _attributes(src, el, where, ("link",) + own)           # thrusters: a child element
    for key in el.attrib:
        if key == "link":
            continue
        x = src.floats(el, key, where)
        out[key] = float(x[0]) if x.size == 1 else x
    for child in el:
        key = child.tag.split("}")[-1]
        cw = f"{where} <uvms:{key}>"
        if key == "thrusters" and vehicle:
            _attributes(src, child, cw, THRUSTER_KEYS)
            req = THRUSTER_KEYS[:4]                    # time_constant, deadband: optional
            th = {k: src.floats(child, k, cw) for k in THRUSTER_KEYS if k in req or k in child.attrib}
            for k in ("positions", "directions"):
                if th[k].size % 3:
                    src.fail(cw, f"{k} needs 3 numbers per thruster")
                th[k] = th[k].reshape(-1, 3)
            out["thrusters"] = {k: float(x[0]) if k not in req and x.size == 1 else x.tolist() for k, x in th.items()}
            continue
        elements = _VEHICLE_ELEMENTS if vehicle else ("added_mass",)     # thrusters: read above
        if key not in elements:
            src.fail(cw, f"unknown element ({closest(key, elements, lambda k: f'uvms:{k}')})")
        x = src.floats(child, None, cw)
        if x.size not in (6, 36):
            src.fail(cw, f"needs 36 numbers (6x6) or 6 (diagonal), got {x.size}")
        out[key] = x.reshape(6, 6) if x.size == 36 else x
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in out.items()}


def _attributes(src, el, where, allowed):
    """Every attribute of `el` is one of `allowed` (else an error naming the closest)."""
    for key in el.attrib:
        if key not in allowed:
            src.fail(where, f"unknown attribute {key!r} ({closest(key, allowed)})")


def _read_hydro(hydro):
    if hydro is None:
        return {}, "hydro"
    if isinstance(hydro, (str, Path)):
        return read_toml(hydro, "a hydrodynamics side file"), str(hydro)
    if not isinstance(hydro, dict):
        raise ModelError(f"hydro: expected a dict or a TOML file path, got {type(hydro).__name__}")
    return hydro, "hydro"


def _overlay(base, extra, allowed, where, groups=()):
    """`extra` (a table of the side file; its notes dropped) over `base`; the keys of a group
    replace all of the group's."""
    extra = {k: v for k, v in extra.items() if k != NOTES}
    check_keys(extra, where, allowed, {k: "not a hydrodynamic key (rigid-body data and kinematics come from "
                                          "the URDF)" for k in _RIGID if k not in allowed})
    for g in groups:
        if any(k in extra for k in g):
            for k in g:
                base.pop(k, None)
    base.update(extra)
    return base


# --- import -------------------------------------------------------------------

def _parse(path):
    """(source name, <robot> element) of a URDF file or URDF text."""
    text = str(path)
    if text.lstrip().startswith("<"):
        src = _Src("<urdf text>")
    else:
        src = _Src(text)
        text = read_text(path, "a URDF")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        hint = " (declare xmlns:uvms on <robot>)" if "unbound prefix" in str(e) else ""
        raise ModelError(f"{src.name}: malformed XML ({e}){hint}") from None
    if root.tag != "robot":
        src.fail(f"<{root.tag}>", "the root element must be <robot>")
    return src, root


def _tree(src, root, exact=None):
    """Links by name, child joints per link, and the serial chain of bodies: each body is a
    moving link (or the root) with its fixed descendants merged in, as a dict with link,
    joint (None for the root), R/p (joint origin in the parent body frame) and members
    [(link, R, p) in the body frame]. `exact`: joint-origin rotations by joint name."""
    links = {}
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            src.fail("<link>", "missing attribute 'name'")
        if name in links:
            src.fail(f"<link name={name!r}>", "duplicate link name")
        links[name] = el
    children, parent_of = {k: [] for k in links}, {}
    for j in root.findall("joint"):
        where = f"<joint name={j.get('name', '?')!r}>"
        jtype = j.get("type")
        if jtype not in ("revolute", "continuous", "fixed"):
            kind = "unknown" if jtype not in ("prismatic", "planar", "floating") else "unsupported"
            src.fail(where, f"{kind} joint type {jtype!r}: only revolute, continuous and fixed joints are "
                            "supported (the vehicle's 6-DOF base is implicit, arms are revolute)")
        if j.find("mimic") is not None:
            src.fail(where, "mimic joints are not supported")
        pl, cl = j.find("parent"), j.find("child")
        p, c = (pl.get("link") if pl is not None else None), (cl.get("link") if cl is not None else None)
        for role, ln in (("parent", p), ("child", c)):
            if ln not in links:
                src.fail(where, f"<{role}> link {ln!r} is not defined" if ln else f"missing <{role} link=...>")
        if c in parent_of:
            src.fail(where, f"link {c!r} is already the child of joint {parent_of[c].get('name')!r}")
        parent_of[c] = j
        children[p].append(j)
    roots = [k for k in links if k not in parent_of]
    if len(roots) != 1:
        src.fail("<robot>", f"expected one root link, found {len(roots)}"
                 + (f": {', '.join(roots)}" if roots else " (the joints form a cycle)"))

    def walk(body, link, R, p):
        body["members"].append((link, R, p))
        for j in children[link]:
            Ro, po = _origin(src, j, f"<joint name={j.get('name')!r}>", exact)
            R2, p2 = R @ Ro, p + R @ po
            if j.get("type") == "fixed":
                walk(body, j.find("child").get("link"), R2, p2)
            else:
                body["moving"].append((j, R2, p2))

    bodies, nxt = [], (None, roots[0], np.eye(3), np.zeros(3))
    while nxt is not None:
        j, link, Rj, pj = nxt
        body = {"link": link, "joint": j, "R": Rj, "p": pj, "members": [], "moving": []}
        walk(body, link, np.eye(3), np.zeros(3))
        if len(body["moving"]) > 1:
            names = ", ".join(repr(m[0].get("name")) for m in body["moving"])
            src.fail(f"<link name={link!r}>", f"not a serial chain: the body has {len(body['moving'])} "
                                               f"moving child joints ({names})")
        bodies.append(body)
        nxt = None
        for jm, R2, p2 in body["moving"]:
            nxt = (jm, jm.find("child").get("link"), R2, p2)
    if sum(len(b["members"]) for b in bodies) != len(links):
        src.fail("<robot>", "some links are not connected to the root")
    return links, children, bodies


def _extensions(src, root, links):
    """uvms:model (key '__model__') and uvms:hydrodynamics elements by link name."""
    ext = {}
    for el in root:
        if not isinstance(el.tag, str) or not el.tag.startswith("{" + NS + "}"):
            continue
        tag = el.tag.split("}")[1]
        if tag == "model":
            ext["__model__"] = el
        elif tag == "origin":
            continue                            # read by _exact_origins
        elif tag == "hydrodynamics":
            ln = el.get("link")
            if ln not in links:
                src.fail("<uvms:hydrodynamics>", f"link {ln!r} is not defined")
            if ln in ext:
                src.fail(f"<uvms:hydrodynamics link={ln!r}>", "duplicate element")
            ext[ln] = el
        else:
            src.fail(f"<uvms:{tag}>", f"unknown element ({closest(tag, _ELEMENTS, lambda k: f'uvms:{k}')})")
    return ext


def _body_data(src, links, ext, b, is_vehicle):
    """The TOML-layout table of one body: merged inertia plus its extension values."""
    where = f"<link name={b['link']!r}>"
    parts, hydro_parts = [], []
    for ln, R, p in b["members"]:
        inr = _link_inertial(src, links[ln])
        if inr is not None and inr[0] > 0:
            parts.append((inr[0], p + R @ inr[1], R @ inr[2] @ R.T))
        if ln in ext:
            hydro_parts.append((ln, R, p, _ext_values(src, ext[ln], f"<uvms:hydrodynamics link={ln!r}>",
                                                      is_vehicle)))
    mass, com, I = _merge_bodies(parts)
    if mass <= 0:
        src.fail(where, "missing <inertial> (a moving body needs mass)" if links[b["link"]].find("inertial") is None
                 else "mass must be > 0")
    _check_inertia(I, f"{src.name}: {where} (with its fixed children)")
    d = {"mass": mass, "com": com.tolist(), ("inertia_com" if is_vehicle else "inertia"): I.tolist()}
    for ln, R, p, h in hydro_parts:
        if ln == b["link"]:
            d.update(h)
            continue
        if set(h) - {"volume", "cob", "added_mass"} or np.ndim(h.get("added_mass", np.zeros((6, 6)))) != 2:
            src.fail(f"<uvms:hydrodynamics link={ln!r}>", "a link on a fixed joint may carry only volume, "
                     "cob and a 6x6 added_mass (put the rest on its moving parent)")
        v0, v1 = d.get("volume", 0.0), h.get("volume", 0.0)
        c0, c1 = np.array(d.get("cob", com)), p + R @ np.array(h.get("cob", np.zeros(3)))
        if v0 + v1 > 0:
            d["volume"], d["cob"] = v0 + v1, ((v0 * c0 + v1 * c1) / (v0 + v1)).tolist()
        if "added_mass" in h:
            A0 = np.array(d.get("added_mass", np.zeros((6, 6))), dtype=float)
            A0 = np.diag(A0) if A0.ndim == 1 else A0
            d["added_mass"] = (A0 + shift_spatial(np.array(h["added_mass"]), R, p)).tolist()
    return d


def _joint_data(src, j, L):
    """Axis, friction (<dynamics>) and torque limit (<limit effort>) of a moving joint into L."""
    jw = f"<joint name={j.get('name')!r}>"
    ax_el = j.find("axis")
    axis = src.floats(ax_el, "xyz", f"{jw} <axis>", 3) if ax_el is not None else np.array([1.0, 0, 0])
    if not np.linalg.norm(axis) > 0:
        src.fail(f"{jw} <axis>", "zero axis")
    L["axis"] = axis.tolist()
    dyn = j.find("dynamics")
    if dyn is not None:
        L.setdefault("friction_viscous", float(src.floats(dyn, "damping", f"{jw} <dynamics>", 1, [0.0])[0]))
        L.setdefault("friction_coulomb", float(src.floats(dyn, "friction", f"{jw} <dynamics>", 1, [0.0])[0]))
    lim = j.find("limit")
    if "tau_max" not in L and lim is not None and lim.get("effort") is not None:
        eff = float(src.floats(lim, "effort", f"{jw} <limit>", 1)[0])
        if 0 < eff < EFFORT_UNLIMITED:                  # 0 means "unspecified" in many URDFs
            L["tau_max"] = eff


def _tool_frame(src, bodies, children, tool_link):
    """(R, p) of the tool frame in the last body: a fixed descendant of it."""
    last = bodies[-1]
    cands = {ln: (R, p) for ln, R, p in last["members"][1:]}
    if tool_link is not None:
        if tool_link not in cands:
            src.fail(f"tool_link={tool_link!r}", "not a link on a fixed joint after the last moving joint")
        return cands[tool_link]
    named = [ln for ln in TOOL_NAMES if ln in cands]
    leaves = [ln for ln in cands if not children[ln]]
    if named:
        return cands[named[0]]
    if len(leaves) == 1:
        return cands[leaves[0]]
    if not leaves:
        return np.eye(3), np.zeros(3)
    src.fail(f"<link name={last['link']!r}>", f"ambiguous tool frame (fixed leaves {', '.join(leaves)}); "
                                              "name one 'end_effector' or pass tool_link=")


def _tau(src, value, where, size):
    try:
        t = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        t = np.zeros(0)
    if t.shape != (size,) or np.any(~(t > 0)):
        src.fail(where, f"tau_max: expected {size} value(s) > 0 (inf allowed), got {value!r}")
    return t


def load_urdf(path, hydro=None, tool_link: str | None = None) -> Model:
    """A `Model` from a URDF file (or URDF text), with hydrodynamics from its uvms extension
    elements and/or `hydro` (dict or TOML path in the preset layout; overrides the file).
    `tool_link` names the end-effector link when the fixed links after the last moving
    joint do not make it unambiguous."""
    src, root = _parse(path)
    links, children, bodies = _tree(src, root, _exact_origins(src, root))
    ext = _extensions(src, root, links)
    hyd, hsrc = _read_hydro(hydro)
    for k in hyd:
        if k not in ("model", "vehicle", "arm", NOTES):
            raise unknown_key(hsrc, k, ("model", "vehicle", "arm"), table=True)
    n = len(bodies) - 1
    h_arm = hyd.get("arm", {})
    check_keys(h_arm, f"{hsrc}: [arm]", ("link", _MOTOR_LAG),
               {k: "kinematics come from the URDF (only motor_time_constant and [[arm.link]] tables are read)"
                for k in ("kinematics", "base_xyz", "base_rpy", "tool_xyz", "tool_rpy", "tool_R")})
    h_links = h_arm.get("link", [])
    if h_links and len(h_links) != n:
        raise ModelError(f"{hsrc}: [[arm.link]]: {len(h_links)} tables for {n} moving joints")

    spec_model = {"name": root.get("name") or Path(src.name).stem}
    if "__model__" in ext:
        el = ext["__model__"]
        _attributes(src, el, "<uvms:model>", _MODEL_KEYS[1:])
        for k in el.attrib:
            spec_model[k] = float(src.floats(el, k, "<uvms:model>", 1)[0])
    _overlay(spec_model, hyd.get("model", {}), _MODEL_KEYS, f"{hsrc}: [model]")
    veh = _body_data(src, links, ext, bodies[0], True)
    h_veh = dict(hyd.get("vehicle", {}))
    if isinstance(h_veh.get("thrusters"), dict):        # over the URDF's thrusters, key by key
        own = {k: v for k, v in h_veh["thrusters"].items() if k != NOTES}
        check_keys(own, f"{hsrc}: [vehicle.thrusters]", THRUSTER_KEYS)
        h_veh["thrusters"] = {**veh.get("thrusters", {}), **own}
    _overlay(veh, h_veh, _VEHICLE_HYDRO, f"{hsrc}: [vehicle]", groups=[("buoyancy", "volume")])
    tau = list(_tau(src, veh.pop("tau_max", [math.inf] * 6), f"vehicle <link name={bodies[0]['link']!r}>", 6))

    arm_links, motor_tc = [], []
    for i, b in enumerate(bodies[1:]):
        L = _body_data(src, links, ext, b, False)
        _joint_data(src, b["joint"], L)
        if h_links:
            _overlay(L, dict(h_links[i]), _LINK_HYDRO, f"{hsrc}: [[arm.link]][{i}]",
                     groups=[("added_mass", "added_mass_linear", "added_mass_angular")])
        tau += list(_tau(src, L.pop("tau_max", math.inf), f"<joint name={b['joint'].get('name')!r}>", 1))
        motor_tc.append(L.pop(_MOTOR_LAG, 0.0))
        L.update(origin_xyz=b["p"].tolist(), origin_R=np.asarray(b["R"]).tolist())
        arm_links.append(L)
    tool_R, tool_p = _tool_frame(src, bodies, children, tool_link)
    spec = {"model": spec_model, "vehicle": veh,
            "arm": {"kinematics": "urdf", "link": arm_links, "tool_xyz": tool_p.tolist(),
                    "tool_R": np.asarray(tool_R).tolist(), _MOTOR_LAG: h_arm.get(_MOTOR_LAG, motor_tc)}}
    model = build_model(spec, source=src.name)
    act = dataclasses.replace(model.actuators, tau_max=jnp.asarray(np.array(tau)))
    return dataclasses.replace(model, actuators=act)
