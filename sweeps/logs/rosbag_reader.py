"""ROS 2 bags (.db3, .mcap, or a bag directory with metadata.yaml) through `rosbags` (pure
Python, no ROS install; the [logs] extra). A signal names its `topic`; the message's field is
the channel's usual one unless `field` (a dotted path) says otherwise:

    nav_msgs/Odometry           position pose.pose.position, quat pose.pose.orientation,
                                nu twist.twist (child frame: the body)
    geometry_msgs/PoseStamped   position pose.position, quat pose.orientation
    geometry_msgs/TwistStamped  nu twist
    sensor_msgs/Imu             quat orientation, omega angular_velocity, accel linear_acceleration
    geometry_msgs/WrenchStamped wrench wrench
    sensor_msgs/JointState      q position, qd velocity, tau_q effort (joints = [names] picks
                                and orders them as the model's joints; default: as logged)
    std_msgs/Float64MultiArray  thrust, pwm (and any channel) data  (also Float32MultiArray)
    std_msgs/Float64            depth (any one-value channel) data

A field that is a Point / Vector3 gives x y z, a Quaternion w x y z (scalar first: ROS names its
fields, so `order` does not apply), a Twist / Wrench its linear / force then angular / torque.
Times: header.stamp (default where the message has a header; [files.NAME] or the signal's
time = "log" takes the bag's receive time instead), in seconds. ROS frames are ENU / FLU
(REP 103): give frame = "ENU/FLU" (the default, as everywhere, is NED/FRD).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import UsageError
from . import checks
from .spec import Raw

EXTRA = "pip install 'uvms-jax[logs]'"
DEFAULT_FIELDS = {
    "nav_msgs/msg/Odometry": {"position": "pose.pose.position", "quat": "pose.pose.orientation",
                              "nu": "twist.twist"},
    "geometry_msgs/msg/PoseStamped": {"position": "pose.position", "quat": "pose.orientation"},
    "geometry_msgs/msg/PoseWithCovarianceStamped": {"position": "pose.pose.position",
                                                    "quat": "pose.pose.orientation"},
    "geometry_msgs/msg/TwistStamped": {"nu": "twist"},
    "sensor_msgs/msg/Imu": {"quat": "orientation", "omega": "angular_velocity", "accel": "linear_acceleration"},
    "geometry_msgs/msg/WrenchStamped": {"wrench": "wrench"},
    "sensor_msgs/msg/JointState": {"q": "position", "qd": "velocity", "tau_q": "effort"},
}
DATA_TYPES = ("std_msgs/msg/Float64MultiArray", "std_msgs/msg/Float32MultiArray", "std_msgs/msg/Float64",
              "std_msgs/msg/Float32")
TIMES = ("header", "log")


def need_rosbags(path):
    """The rosbags modules, or a UsageError of one line naming the extra."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        suffix = Path(path).suffix or " bag"
        raise UsageError(f"{path}: reading {suffix} logs needs the [logs] extra: {EXTRA}") from None
    return AnyReader, get_typestore(Stores.ROS2_HUMBLE)


def _fields(msg):
    return [k for k in getattr(msg, "__dataclass_fields__", {})] or [k for k in dir(msg) if not k.startswith("_")]


def _get(msg, path: str, where: str):
    v = msg
    for part in path.split("."):
        if not hasattr(v, part):
            raise UsageError(f"{where}: message has no field {part!r} in {path!r} "
                             f"({checks.hint(part, _fields(v), 'fields')})")
        v = getattr(v, part)
    return v


def _values(v, where: str):
    """A message field as a flat list of floats (module notes for the composite types)."""
    if hasattr(v, "w") and hasattr(v, "x"):
        return [v.w, v.x, v.y, v.z]
    if hasattr(v, "x") and hasattr(v, "y") and hasattr(v, "z"):
        return [v.x, v.y, v.z]
    if hasattr(v, "linear") and hasattr(v, "angular"):
        return _values(v.linear, where) + _values(v.angular, where)
    if hasattr(v, "force") and hasattr(v, "torque"):
        return _values(v.force, where) + _values(v.torque, where)
    if hasattr(v, "data"):
        return _values(v.data, where)
    if isinstance(v, (int, float, np.floating, np.integer)) and not isinstance(v, bool):
        return [float(v)]
    try:
        return [float(x) for x in np.asarray(v, float).reshape(-1)]
    except (TypeError, ValueError):
        raise UsageError(f"{where}: field of type {type(v).__name__} is not numbers") from None


def _stamp(msg):
    h = getattr(msg, "header", None)
    if h is None:
        return None
    return h.stamp.sec + 1e-9 * h.stamp.nanosec


def read(path: Path, fspec, specs, m_thrusters=None) -> dict:
    """{key: Raw} of the map's signals from the bag `path` (module notes)."""
    path = Path(path)
    if not path.exists():
        raise UsageError(f"{path}: no such bag")
    AnyReader, store = need_rosbags(path)
    for s in specs:
        if s.topic is None:
            raise UsageError(f"{s.where}: a ROS bag signal needs topic = \"/...\"")
        if s.columns is not None:
            raise UsageError(f"{s.where}: a ROS bag signal takes field (a dotted path), not columns")
        if s.order != "wxyz":
            raise UsageError(f"{s.where}: a ROS quaternion has named fields: remove order")
        checks.choice(s.time or fspec.time or "header", TIMES, s.where, "time (header | log)")
    topics = {s.topic for s in specs}
    try:
        with AnyReader([path], default_typestore=store) as reader:
            have = {c.topic: c.msgtype for c in reader.connections}
            for s in specs:
                if s.topic not in have:
                    raise UsageError(f"{path}: no topic {s.topic!r} for {s.key} "
                                     f"({checks.hint(s.topic, sorted(have), 'topics')})")
            msgs = {tp: [] for tp in topics}
            conns = [c for c in reader.connections if c.topic in topics]
            for conn, stamp, raw in reader.messages(connections=conns):
                msgs[conn.topic].append((stamp, reader.deserialize(raw, conn.msgtype)))
    except UsageError:
        raise
    except Exception as e:          # rosbags' own errors: not a bag, damaged, unknown storage
        raise UsageError(f"{path}: cannot be read as a ROS 2 bag ({type(e).__name__}: {str(e)[:80]})") from None
    out = {}
    for s in specs:
        where = f"{path}: {s.topic} ({s.key})"
        mtype = have[s.topic]
        field = s.field or DEFAULT_FIELDS.get(mtype, {}).get(s.channel) or ("data" if mtype in DATA_TYPES else None)
        if field is None:
            raise UsageError(f"{where}: no default field of {mtype} for {s.channel}: give field = \"...\"")
        got = msgs[s.topic]
        if not got:
            raise UsageError(f"{where}: topic has no messages")
        how = s.time or fspec.time or "header"
        ts, ys = [], []
        for i, (stamp, m) in enumerate(got):
            t = _stamp(m) if how == "header" else None
            if how == "header" and t is None:
                if s.time == "header" or fspec.time == "header":
                    raise UsageError(f"{where}: {mtype} has no header: time = \"log\"")
                t = stamp * 1e-9
            elif t is None:
                t = stamp * 1e-9
            v = _get(m, field, where)
            if s.joints is not None:
                names = list(m.name)
                vals = _values(v, where)
                row = []
                for j in s.joints:
                    if j not in names:
                        raise UsageError(f"{where}: message {i + 1} has no joint {j!r} "
                                         f"({checks.hint(j, names, 'joints')})")
                    k = names.index(j)
                    row.append(vals[k] if k < len(vals) else np.nan)
                vals = row
            else:
                vals = _values(v, where)
            if s.per is not None:
                vals = vals + _values(_get(m, s.per, where), where)[:1]
            if ys and len(vals) != len(ys[0]):
                raise UsageError(f"{where}: message {i + 1} has {len(vals)} values of {field}, "
                                 f"the first {len(ys[0])}")
            ts.append(t)
            ys.append(vals)
        y = np.asarray(ys, float)
        cols = [f"{field}[{j}]" for j in range(y.shape[1])]
        if s.joints is not None:
            cols = [f"{field}[{j}]" for j in s.joints] + ([s.per] if s.per else [])
        out[s.key] = Raw(t=np.asarray(ts, float), y=y, columns=cols, source=f"{path}:{s.topic}:{field}",
                         rows=np.arange(1, len(ts) + 1), label="message", time_unit="s")
    return out
