"""Logs in (sweeps.logs): each reader round-trips a file the test wrote from a known truth, bad
input is one UsageError line naming the file and the field, and the Hinsdale map reads the six
real trials with physical sense. numpy only: no simulation, no JAX compilation."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

import sweeps.logs as logs
from sweeps.errors import UsageError
from sweeps.logs import units
from uvms_jax import frames
from uvms_jax.identify.data import Experiment, Signal

ROOT = Path(__file__).resolve().parents[1]
HINSDALE = ROOT.parent.joinpath("shared", "data", "hinsdale", "data", "hinsdale-data-2023")
HINSDALE_REL = "/".join(("..", "shared", "data", "hinsdale"))    # beside the checkout (not tracked)
HINSDALE_MAP = ROOT / "docs" / "examples" / "logs" / "hinsdale.toml"
EXACT = 1e-9            # values written with repr() come back to rounding of the conversions
F32 = 2e-6              # float32 fields (DataFlash): relative quantisation ~6e-8, x unit factors
STAMP = 1e-9            # ROS stamps: integer nanoseconds
N_J, M_T = 4, 8


# --- a known truth ------------------------------------------------------------------------

def truth(n=120, seed=0):
    """A short NED/FRD experiment with irregular stamps per signal; yaw crosses pi."""
    rng = np.random.default_rng(seed)

    def stamps(k, lo, hi):
        return np.round(np.cumsum(rng.uniform(lo, hi, k)), 6)

    t = stamps(n, 0.005, 0.02)
    rpy = np.stack([0.3 * np.sin(3 * t), 0.2 * np.cos(2 * t), 2.6 + 0.8 * t], axis=1)
    quat = units.continuous(units.euler_to_quat(rpy))
    pos = np.stack([np.sin(t), 0.5 * t, 2.0 - 0.1 * t], axis=1)
    nu = np.stack([np.cos(t), 0.1 * t, -0.2 * t, 0.1 * np.sin(t), 0.05 * t, 0.8 + 0 * t], axis=1)
    t2 = stamps(n // 2, 0.02, 0.05)
    q = np.stack([np.pi + 0.3 * np.sin(t2), 1.5 + 0.2 * t2, 1.6 - 0.1 * t2, 3.0 + 0 * t2], axis=1)
    t3 = stamps(n // 3, 0.03, 0.06)
    thrust = np.round(rng.uniform(-30, 40, (len(t3), M_T)), 6)
    sig = {
        "position": Signal("position", t, pos), "quat": Signal("quat", t, quat), "nu": Signal("nu", t, nu),
        "omega": Signal("omega", t, nu[:, 3:]), "accel": Signal("accel", t, np.tile([0.1, -0.2, -9.8], (n, 1))),
        "q": Signal("q", t2, q), "qd": Signal("qd", t2, np.gradient(q, t2, axis=0)),
        "thrust": Signal("thrust", t3, thrust), "wrench": Signal("wrench", t3, thrust[:, :6]),
        "depth": Signal("depth", t3, 2.0 - 0.1 * t3),
    }
    return Experiment("truth", sig)


def assert_close(a: Signal, b: Signal, tol=EXACT, ttol=EXACT):
    assert a.y.shape == b.y.shape, (a.source, a.y.shape, b.y.shape)
    np.testing.assert_allclose(a.t, b.t, atol=ttol, rtol=0)
    np.testing.assert_allclose(a.y, b.y, atol=tol * max(1.0, float(np.abs(b.y).max())), rtol=0)


def one_line(excinfo, *words):
    msg = str(excinfo.value)
    assert "\n" not in msg, msg
    for w in words:
        assert w in msg, (w, msg)
    return msg


def write_csv(path, header, rows):
    lines = [",".join(header)] + [",".join("" if v is None else repr(float(v)) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_map(path, text):
    path.write_text(text)
    return path


# --- frames -------------------------------------------------------------------------------

def test_quaternion_frames_match_the_rotation_matrices():
    """R_NED<-FRD = T R_ENU<-FLU F (uvms_jax.frames notes), checked on random attitudes."""
    rng = np.random.default_rng(1)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    T = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]])
    F = np.diag([1.0, -1.0, -1.0])
    got = units.quat_to_rot(units.convert("quat", q, "ENU", "FLU"))
    np.testing.assert_allclose(got, T @ units.quat_to_rot(q) @ F, atol=1e-12)
    # the Euler angles as uvms_jax.frames converts them
    eul = units.quat_to_euler(q)
    ok = np.abs(eul[:, 1]) < 1.4
    e_ned = units.quat_to_euler(units.convert("quat", q, "ENU", "FLU"))
    d = e_ned[ok] - frames.euler(eul[ok])
    np.testing.assert_allclose(np.angle(np.exp(1j * d)), 0, atol=1e-9)
    np.testing.assert_allclose(units.convert("position", q[:, :3], "ENU"), frames.world_vector(q[:, :3]))
    nu = rng.normal(size=(5, 6))
    np.testing.assert_allclose(units.convert("nu", nu, body="FLU"), frames.body_velocity(nu))


# --- CSV ------------------------------------------------------------------------------------

PER_SENSOR_MAP = """
[files.nav]
time = "stamp_ms"
time_unit = "ms"
[files.arm]
time = "time"

[signals.position]
file = "nav"
columns = ["e_cm", "n_cm", "u_cm"]
unit = "cm"
frame = "ENU"
[signals.quat]
file = "nav"
columns = ["qx", "qy", "qz", "qw"]
order = "xyzw"
frame = "ENU/FLU"
[signals."quat.euler"]
file = "nav"
columns = ["roll_deg", "pitch_deg", "yaw_deg"]
form = "euler"
unit = "deg"
frame = "ENU/FLU"
[signals.omega]
file = "nav"
columns = ["gx", "gy", "gz"]
unit = "deg/s"
frame = "FLU"
[signals.q]
file = "arm"
columns = ["j_e", "j_d", "j_c", "j_b"]
offset = [-3.07, 0.0, 0.0, -2.879]
noise = 0.002

[[experiment]]
name = "run-1"
files = { nav = "run1_nav.csv", arm = "run1_arm.csv" }
[[experiment]]
name = "run-1-late"
files = { nav = "run1_nav.csv", arm = "run1_arm.csv" }
window = [0.5, 1.2]
"""


def _enu_flu_quat(q_ned):
    return units.quat_mul(units.quat_mul(units.Q_T, q_ned), units.Q_F)      # its own inverse


def write_per_sensor(tmp_path, tr):
    """Two CSV files with their own stamps, in ENU/FLU, cm, deg, ms, xyzw, raw joint values."""
    p, q = tr["position"], tr["quat"]
    q_enu = _enu_flu_quat(q.y)
    q_enu[1::2] *= -1                                 # the sign ambiguity of logged quaternions
    e_enu = units.quat_to_euler(q_enu)
    omega_flu = tr["omega"].y * [1, -1, -1]
    rows = [[t * 1e3, *(frames.world_vector(pp) * 100), *qq[[1, 2, 3, 0]], *np.degrees(ee), *np.degrees(w)]
            for t, pp, qq, ee, w in zip(p.t, p.y, q_enu, e_enu, omega_flu)]
    write_csv(tmp_path / "run1_nav.csv", ["stamp_ms", "e_cm", "n_cm", "u_cm", "qx", "qy", "qz", "qw", "roll_deg",
                                          "pitch_deg", "yaw_deg", "gx", "gy", "gz"], rows)
    j = tr["q"]
    write_csv(tmp_path / "run1_arm.csv", ["time", "j_e", "j_d", "j_c", "j_b"],
              [[t, *(qq + [3.07, 0, 0, 2.879])] for t, qq in zip(j.t, j.y)])
    return write_map(tmp_path / "map.toml", PER_SENSOR_MAP)


def test_csv_per_sensor_files_round_trip_through_the_map(tmp_path):
    tr = truth()
    mp = write_per_sensor(tmp_path, tr)
    full, late = logs.read(mp, n_joints=N_J)
    assert (full.name, late.name) == ("run-1", "run-1-late")
    for k in ("position", "quat", "omega", "q"):
        assert_close(full[k], tr[k])
    assert_close(full["quat.euler"], tr["quat"])
    assert full["quat.euler"].name == "quat"
    np.testing.assert_allclose(full["q"].noise, [0.002] * 4)
    assert late.span()[0] >= 0.5 and late.span()[1] <= 1.2
    # the same files from another folder: --data-root
    other = tmp_path / "elsewhere"
    other.mkdir()
    shutil.move(str(mp), other / "map.toml")
    (full2, _) = logs.read(other / "map.toml", data_root=tmp_path)
    assert_close(full2["position"], tr["position"])


def test_wide_csv_round_trips_without_a_map(tmp_path):
    tr = truth()
    extra = Signal("quat", tr["quat"].t[::3], tr["quat"].y[::3])
    exp = Experiment("wide", {**tr.signals, "quat.imu": extra})
    path = logs.experiment_to_csv(exp, tmp_path / "wide.csv")
    back = logs.read_file(path, n_joints=N_J, m_thrusters=M_T)
    assert set(back.signals) == set(exp.signals)
    for k in exp.signals:
        assert_close(back[k], exp[k])
        assert back[k].name == exp[k].name


# --- npz --------------------------------------------------------------------------------------

def test_experiment_npz_round_trips(tmp_path):
    tr = truth()
    noisy = Signal("q", tr["q"].t, tr["q"].y, noise=np.full(4, 0.01))
    exp = Experiment("npz-run", {**tr.signals, "q": noisy})
    back = logs.read_file(logs.experiment_to_npz(exp, tmp_path / "log.npz"))
    assert back.name == "npz-run" and set(back.signals) == set(exp.signals)
    for k in exp.signals:
        assert_close(back[k], exp[k])
    np.testing.assert_allclose(back["q"].noise, 0.01)


def _trajectory_npz(path, tr, n=4, m=M_T):
    """A trajectory.npz with the arrays `uvms simulate` writes (sweeps/commands/simulate.py)."""
    t = tr["position"].t
    T = len(t)
    rng = np.random.default_rng(3)
    euler = units.quat_to_euler(tr["quat"].y)
    arrays = dict(t=t, p=tr["position"].y, quat=tr["quat"].y, euler=euler, nu=tr["nu"].y,
                  q=rng.normal(size=(T, n)), qd=rng.normal(size=(T, n)), ref_p=np.zeros((T, 3)),
                  ref_euler=np.zeros((T, 3)), ref_q=np.zeros((T, n)), tip_p=np.zeros((T, 3)),
                  e_pose=np.zeros((T, 6)), current=np.zeros((T, 3)), tau_cmd=rng.normal(size=(T, 6 + n)),
                  tau_applied=rng.normal(size=(T, 6 + n)), actuator=rng.normal(size=(T, m + n)),
                  actuator_cmd=rng.normal(size=(T, m + n)), meas_p=tr["position"].y + 0.01,
                  meas_euler=euler, meas_nu=tr["nu"].y, meas_q=rng.normal(size=(T, n)))
    arrays["thrust"], arrays["thrust_cmd"] = arrays["actuator"][:, :m], arrays["actuator_cmd"][:, :m]
    np.savez(path, **{k: np.asarray(v, np.float32 if k != "t" else np.float64) for k, v in arrays.items()})
    return arrays


def test_trajectory_npz_of_simulate_reads_back(tmp_path):
    tr = truth()
    (tmp_path / "run").mkdir()
    a = _trajectory_npz(tmp_path / "run" / "trajectory.npz", tr)
    exp = logs.read_file(tmp_path / "run" / "trajectory.npz", n_joints=N_J, m_thrusters=M_T)
    assert exp.name == "run"
    f32 = lambda x: np.asarray(x, np.float32).astype(float)          # noqa: E731
    # the run had sensors (meas_p differs from p): the measurements are the channels, the
    # truth comes as ".true"
    np.testing.assert_allclose(exp["position"].y, f32(a["meas_p"]), atol=0)
    np.testing.assert_allclose(exp["position.true"].y, f32(a["p"]), atol=0)
    np.testing.assert_allclose(exp["quat"].y, tr["quat"].y, atol=1e-6)               # from meas_euler
    np.testing.assert_allclose(exp["quat.true"].y, tr["quat"].y, atol=1e-6)
    np.testing.assert_allclose(exp["q"].y, f32(a["meas_q"]), atol=0)
    # the commands acting over [t, t + dt): the actuators' commands, the delay already applied
    np.testing.assert_allclose(exp["thrust"].y, f32(a["thrust_cmd"]), atol=0)
    np.testing.assert_allclose(exp["thrust.applied"].y, f32(a["thrust"]), atol=0)
    np.testing.assert_allclose(exp["tau_q"].y, f32(a["tau_applied"])[:, 6:], atol=0)
    assert "wrench" not in exp                                                       # thrusters drive it
    assert exp["position.true"].name == "position"
    # without sensors the measurements are the state: each channel once
    plain = {k: v for k, v in a.items() if not k.startswith("meas_")}
    plain.update(meas_p=a["p"], meas_euler=a["euler"], meas_nu=a["nu"], meas_q=a["q"])
    (tmp_path / "clean").mkdir()
    np.savez(tmp_path / "clean" / "trajectory.npz",
             **{k: np.asarray(v, np.float32 if k != "t" else np.float64) for k, v in plain.items()})
    exp = logs.read_file(tmp_path / "clean" / "trajectory.npz", n_joints=N_J, m_thrusters=M_T)
    assert not any(k.endswith(".true") for k in exp.signals)
    np.testing.assert_allclose(exp["position"].y, f32(a["p"]), atol=0)


def test_npz_through_a_map(tmp_path):
    tr = truth()
    _trajectory_npz(tmp_path / "sim.npz", tr)
    mp = write_map(tmp_path / "map.toml", """
[files.sim]
path = "sim.npz"
time = "t"
[signals.position]
file = "sim"
field = "p"
[signals.depth]
file = "sim"
field = "p"
columns = [2]
[signals.quat]
file = "sim"
field = "euler"
form = "euler"
""")
    (exp,) = logs.read(mp)
    assert exp.name == "map"
    np.testing.assert_allclose(exp["depth"].y[:, 0], exp["position"].y[:, 2])
    np.testing.assert_allclose(exp["quat"].y, tr["quat"].y, atol=1e-6)


# --- ROS 2 bags --------------------------------------------------------------------------------

def _write_bag(path, tr, plugin):
    rosbags = pytest.importorskip("rosbags", reason="the ROS 2 bag reader needs rosbags (the [logs] extra)")
    del rosbags
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_HUMBLE)
    M = ts.types
    Time, Header = M["builtin_interfaces/msg/Time"], M["std_msgs/msg/Header"]
    V3, P, Qm = M["geometry_msgs/msg/Vector3"], M["geometry_msgs/msg/Point"], M["geometry_msgs/msg/Quaternion"]

    def header(t):
        ns = int(round(t * 1e9))
        return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="base_link")

    def v3(v):
        return V3(x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def quat(q):                                   # ENU/FLU, as ROS logs it
        return Qm(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0]))

    p, q, nu = tr["position"], tr["quat"], tr["nu"]
    q_enu = _enu_flu_quat(q.y)
    msgs = []
    for k, t in enumerate(p.t):
        pose = M["geometry_msgs/msg/Pose"](position=P(*frames.world_vector(p.y[k])), orientation=quat(q_enu[k]))
        nf = frames.body_velocity(nu.y[k])
        twist = M["geometry_msgs/msg/Twist"](linear=v3(nf[:3]), angular=v3(nf[3:]))
        odom = M["nav_msgs/msg/Odometry"](
            header=header(t), child_frame_id="base_link",
            pose=M["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=M["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))
        imu = M["sensor_msgs/msg/Imu"](header=header(t), orientation=quat(q_enu[k]), orientation_covariance=np.zeros(9),
                                       angular_velocity=v3(nf[3:]), angular_velocity_covariance=np.zeros(9),
                                       linear_acceleration=v3(tr["accel"].y[k] * [1, -1, -1]),
                                       linear_acceleration_covariance=np.zeros(9))
        msgs += [("/odom", odom, t), ("/imu", imu, t)]
    jq = tr["q"]
    for k, t in enumerate(jq.t):
        names = ["axis_b", "axis_c", "axis_d", "axis_e", "axis_a"]        # logged in another order
        msgs.append(("/joints", M["sensor_msgs/msg/JointState"](
            header=header(t), name=names, position=np.r_[jq.y[k, ::-1], 0.001],
            velocity=np.r_[tr["qd"].y[k, ::-1], 0.0], effort=np.zeros(0)), t))
    th = tr["thrust"]
    for k, t in enumerate(th.t):
        lay = M["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
        msgs.append(("/thrusters", M["std_msgs/msg/Float64MultiArray"](layout=lay, data=th.y[k].astype(float)), t))
        w = tr["wrench"].y[k] * [1, -1, -1, 1, -1, -1]
        msgs.append(("/wrench", M["geometry_msgs/msg/WrenchStamped"](
            header=header(t), wrench=M["geometry_msgs/msg/Wrench"](force=v3(w[:3]), torque=v3(w[3:]))), t))
    storage = StoragePlugin.MCAP if plugin == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=storage) as w:
        conns = {}
        for topic, msg, t in sorted(msgs, key=lambda m: m[2]):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=ts)
            w.write(conns[topic], int(round(t * 1e9)) + 1000, ts.serialize_cdr(msg, msg.__msgtype__))
    return path


BAG_MAP = """
[files.bag]
path = "{bag}"
[signals.position]
file = "bag"
topic = "/odom"
frame = "ENU"
[signals.quat]
file = "bag"
topic = "/odom"
frame = "ENU/FLU"
[signals.nu]
file = "bag"
topic = "/odom"
frame = "FLU"
[signals."quat.imu"]
file = "bag"
topic = "/imu"
frame = "ENU/FLU"
[signals.accel]
file = "bag"
topic = "/imu"
frame = "FLU"
[signals.q]
file = "bag"
topic = "/joints"
joints = ["axis_e", "axis_d", "axis_c", "axis_b"]
[signals.thrust]
file = "bag"
topic = "/thrusters"
[signals.wrench]
file = "bag"
topic = "/wrench"
frame = "FLU"
"""


@pytest.mark.parametrize("plugin", ["mcap", "db3"])
def test_ros2_bag_round_trips(tmp_path, plugin):
    tr = truth(n=60)
    bag = _write_bag(tmp_path / f"bag_{plugin}", tr, plugin)
    target = next(bag.glob("*.mcap")).name if plugin == "mcap" else bag.name     # a bare .mcap, or the folder
    rel = f"{bag.name}/{target}" if plugin == "mcap" else target
    (exp,) = logs.read(write_map(tmp_path / "map.toml", BAG_MAP.format(bag=rel)), n_joints=N_J, m_thrusters=M_T)
    for k in ("position", "quat", "nu", "accel", "q", "wrench"):
        assert_close(exp[k], tr[k], ttol=STAMP)
    assert_close(exp["thrust"], tr["thrust"], ttol=1e-6 + STAMP)      # no header: the bag's receive time
    assert_close(exp["quat.imu"], tr["quat"], ttol=STAMP)


# --- ArduSub DataFlash -------------------------------------------------------------------------

def _write_bin(path, tr, m=M_T):
    pytest.importorskip("pymavlink", reason="the DataFlash reader needs pymavlink (the [logs] extra)")
    from sweeps.logs.dataflash_reader import write_dataflash
    q = tr["quat"]
    eul = np.degrees(units.quat_to_euler(q.y))
    us = lambda t: int(round(t * 1e6))                                 # noqa: E731
    th = tr["thrust"]
    pwm = np.round(1500 + 10 * th.y[:, :m]).astype(int)
    dt = 0.05
    nu = tr["nu"]
    write_dataflash(path, {
        "ATT": ("Qffffff", ["TimeUS", "DesRoll", "Roll", "DesPitch", "Pitch", "DesYaw", "Yaw"],
                [[us(t), 0, e[0], 0, e[1], 0, e[2]] for t, e in zip(q.t, eul)]),
        "IMU": ("QBffffff", ["TimeUS", "I", "GyrX", "GyrY", "GyrZ", "AccX", "AccY", "AccZ"],
                [[us(t), i, *w, *a] for t, w, a in zip(q.t, tr["omega"].y, tr["accel"].y) for i in (0, 1)]),
        "RCOU": ("Q" + "H" * 14, ["TimeUS"] + [f"C{i + 1}" for i in range(14)],
                 [[us(t), *p, *([1500] * (14 - m))] for t, p in zip(th.t, pwm)]),
        "BARO": ("QBf", ["TimeUS", "I", "Alt"], [[us(t), 0, -d] for t, d in zip(th.t, tr["depth"].y[:, 0])]),
        "VISO": ("Qfffffff", ["TimeUS", "dt", "AngDX", "AngDY", "AngDZ", "PosDX", "PosDY", "PosDZ"],
                 [[us(t), dt, *(v[3:] * dt), *(v[:3] * dt)] for t, v in zip(nu.t, nu.y)]),
    })
    return pwm


def test_dataflash_round_trips_without_and_with_a_map(tmp_path):
    tr = truth(n=60)
    pwm = _write_bin(tmp_path / "00000001.BIN", tr)
    exp = logs.read_file(tmp_path / "00000001.BIN", m_thrusters=M_T)
    assert set(exp.signals) == {"quat", "omega", "accel", "pwm", "depth", "nu"}
    assert_close(exp["quat"], tr["quat"], tol=F32, ttol=1e-6)
    assert_close(exp["omega"], tr["omega"], tol=F32, ttol=1e-6)
    assert_close(exp["accel"], tr["accel"], tol=F32, ttol=1e-6)
    assert_close(exp["depth"], tr["depth"], tol=F32, ttol=1e-6)
    assert_close(exp["nu"], tr["nu"], tol=F32, ttol=1e-6)
    np.testing.assert_array_equal(exp["pwm"].y, pwm)
    mp = write_map(tmp_path / "map.toml", """
[files.fc]
path = "00000001.BIN"
[signals.omega]
file = "fc"
message = "IMU"
instance = 1
[signals.pwm]
file = "fc"
message = "RCOU"
columns = ["C1", "C2", "C3", "C4", "C5", "C6", "C7", "C8"]
""")
    (exp2,) = logs.read(mp, m_thrusters=M_T)
    assert_close(exp2["omega"], tr["omega"], tol=F32, ttol=1e-6)
    np.testing.assert_array_equal(exp2["pwm"].y, pwm)


# --- bad input: one line naming the file and the field ------------------------------------------

SIMPLE_MAP = """
[files.nav]
path = "nav.csv"
[signals.position]
file = "nav"
columns = ["x", "y", "z"]
{extra}
"""


def _nav(tmp_path, rows, extra="", header=("time", "x", "y", "z")):
    write_csv(tmp_path / "nav.csv", list(header), rows)
    return write_map(tmp_path / "map.toml", SIMPLE_MAP.format(extra=extra))


GOOD = [[0.0, 1, 2, 3], [0.1, 1, 2, 3], [0.2, 1, 2, 3]]


@pytest.mark.parametrize("rows, extra, words", [
    ([[0.0, 1, 2, 3], [0.1, 1, float("nan"), 3], [0.2, 1, 2, 3]], "", ["nav.csv", "y", "NaN", "line 3"]),
    ([[0.0, 1, 2, 3], [0.1, 1, None, 3], [0.2, 1, 2, 3]], "", ["nav.csv", "y", "NaN", "line 3"]),
    ([[0.0, 1, 2, 3], [0.2, 1, 2, 3], [0.1, 1, 2, 3]], "", ["nav.csv", "time goes back", "line 4"]),
    ([[0.0, 1, 2, 3], [0.1, 1, 2, 3], [0.1, 1, 2, 3]], "", ["nav.csv", "duplicated timestamp", "0.1"]),
    (GOOD, 'unit = "furlong"', ["map.toml", "signals.position", "furlong", "unknown unit"]),
    (GOOD, 'unit = "deg"', ["map.toml", "signals.position", "'deg'", "not a length unit"]),
    (GOOD, 'frame = "NEU"', ["map.toml", "signals.position", "unknown frame 'NEU'"]),
    (GOOD, 'frame = "FLU"', ["map.toml", "signals.position", "world frame"]),
    (GOOD, 'colums = ["x"]', ["map.toml", "signals.position", "unknown key 'colums'", "did you mean 'columns'"]),
    (GOOD, 'on_nan = "skip"', ["map.toml", "on_nan", "'skip'"]),
])
def test_bad_csv_logs_are_one_line(tmp_path, rows, extra, words):
    mp = _nav(tmp_path, rows, extra)
    with pytest.raises(UsageError) as e:
        logs.read(mp)
    one_line(e, *words)


def test_nan_rows_dropped_and_duplicates_kept_first_on_request(tmp_path):
    rows = [[0.0, 1, 2, 3], [0.1, 1, float("nan"), 3], [0.2, 4, 5, 6], [0.2, 7, 8, 9], [0.3, 1, 2, 3]]
    (exp,) = logs.read(_nav(tmp_path, rows, 'on_nan = "drop"\nduplicates = "first"'))
    np.testing.assert_allclose(exp["position"].t, [0.0, 0.2, 0.3])
    np.testing.assert_allclose(exp["position"].y[1], [4, 5, 6])


def test_repeated_values_at_new_stamps_are_kept(tmp_path):
    """Hinsdale's joint feedback repeats VALUES at increasing stamps: those rows are samples."""
    rows = [[0.0, 1, 2, 3], [0.02, 1, 2, 3], [0.04, 1, 2, 3], [0.06, 2, 2, 3]]
    (exp,) = logs.read(_nav(tmp_path, rows))
    assert len(exp["position"].t) == 4


@pytest.mark.parametrize("case, words", [
    ("missing column", ["nav.csv", "no column 'z'", "did you mean 'zz'"]),
    ("missing file", ["nav.csv", "no such file"]),
    ("empty file", ["nav.csv", "empty"]),
    ("binary file", ["nav.csv", "binary"]),
    ("directory", ["nav.csv", "directory"]),
    ("text cell", ["nav.csv", "x", "line 2", "not a number"]),
    ("unknown channel", ["map.toml", "unknown channel 'positon'", "did you mean 'position'"]),
    ("unknown file table", ["map.toml", "file 'navv'", "did you mean 'nav'"]),
    ("malformed map", ["map.toml", "malformed TOML"]),
    ("empty map", ["map.toml", "empty"]),
    ("wrong width", ["map.toml", "signals.position", "3 columns", "got 2"]),
    ("joints of the model", ["map.toml", "signals.q", "4 columns but the model has 5 joints"]),
])
def test_bad_inputs_are_one_line(tmp_path, case, words):
    mp = _nav(tmp_path, GOOD)
    nav = tmp_path / "nav.csv"
    kw = {}
    if case == "missing column":
        _nav(tmp_path, GOOD, header=("time", "x", "y", "zz"))
    elif case == "missing file":
        nav.unlink()
    elif case == "empty file":
        nav.write_text("")
    elif case == "binary file":
        nav.write_bytes(b"time,x\0\x01\x02")
    elif case == "directory":
        nav.unlink()
        nav.mkdir()
    elif case == "text cell":
        nav.write_text("time,x,y,z\n0.0,one,2,3\n")
    elif case == "unknown channel":
        write_map(mp, SIMPLE_MAP.format(extra="").replace("signals.position", "signals.positon"))
    elif case == "unknown file table":
        write_map(mp, SIMPLE_MAP.format(extra="").replace('file = "nav"', 'file = "navv"'))
    elif case == "malformed map":
        write_map(mp, "[files.nav\n")
    elif case == "empty map":
        write_map(mp, "")
    elif case == "wrong width":
        write_map(mp, SIMPLE_MAP.format(extra="").replace('"x", "y", "z"', '"x", "y"'))
    elif case == "joints of the model":
        write_map(mp, SIMPLE_MAP.format(extra="").replace("signals.position", "signals.q")
                  .replace('"x", "y", "z"', '"x", "y", "z", "x"'))
        kw = {"n_joints": 5}
    with pytest.raises(UsageError) as e:
        logs.read(mp, **kw)
    one_line(e, *words)


def test_read_file_refuses_what_needs_a_map(tmp_path):
    p = tmp_path / "log.csv"
    write_csv(p, ["time", "x_pose"], [[0.0, 1.0]])
    with pytest.raises(UsageError) as e:
        logs.read_file(p)
    one_line(e, "log.csv", "x_pose", "map file")
    with pytest.raises(UsageError) as e:
        logs.read_file(tmp_path / "x.db3")
    one_line(e, "x.db3", "no such")
    (tmp_path / "x.db3").write_bytes(b"\0")
    with pytest.raises(UsageError) as e:
        logs.read_file(tmp_path / "x.db3")
    one_line(e, "x.db3", "needs a map file")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(UsageError) as e:
        logs.read_file(tmp_path / "bad.npz")
    one_line(e, "bad.npz", "not an npz")


def test_missing_topic_and_joint_are_named(tmp_path):
    tr = truth(n=20)
    bag = _write_bag(tmp_path / "bag", tr, "mcap")
    mp = write_map(tmp_path / "map.toml", BAG_MAP.format(bag=bag.name).replace('"/imu"', '"/imuu"'))
    with pytest.raises(UsageError) as e:
        logs.read(mp, n_joints=N_J)
    one_line(e, "bag", "no topic '/imuu'", "did you mean '/imu'")
    mp = write_map(tmp_path / "map.toml", BAG_MAP.format(bag=bag.name).replace('joints = ["axis_e"', 'joints = ["axis_f"'))
    with pytest.raises(UsageError) as e:
        logs.read(mp, n_joints=N_J)
    one_line(e, "/joints", "no joint 'axis_f'")


def test_missing_dataflash_message_and_field_are_named(tmp_path):
    tr = truth(n=20)
    _write_bin(tmp_path / "fc.bin", tr)
    mp = write_map(tmp_path / "map.toml", '[files.fc]\npath = "fc.bin"\n[signals.depth]\nfile = "fc"\nmessage = "BAR0"\n')
    with pytest.raises(UsageError) as e:
        logs.read(mp)
    one_line(e, "fc.bin", "no message 'BAR0'", "did you mean 'BARO'")
    mp = write_map(tmp_path / "map.toml", '[files.fc]\npath = "fc.bin"\n[signals.depth]\nfile = "fc"\n'
                   'message = "BARO"\ncolumns = ["Altt"]\n')
    with pytest.raises(UsageError) as e:
        logs.read(mp)
    one_line(e, "fc.bin", "BARO", "no field 'Altt'", "did you mean 'Alt'")


@pytest.mark.parametrize("suffix, module", [(".mcap", "rosbags"), (".bin", "pymavlink")])
def test_missing_extra_is_one_line(tmp_path, monkeypatch, suffix, module):
    for name in list(sys.modules):
        if name == module or name.startswith(module + "."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, module, None)
    log = tmp_path / f"run{suffix}"
    log.write_bytes(b"\xa3\x95\x80")
    fmt = "rosbag" if suffix == ".mcap" else "dataflash"
    sel = 'topic = "/odom"' if suffix == ".mcap" else 'message = "ATT"'
    mp = write_map(tmp_path / "map.toml", f'[files.f]\npath = "run{suffix}"\nformat = "{fmt}"\n'
                   f'[signals.quat]\nfile = "f"\n{sel}\n')
    with pytest.raises(UsageError) as e:
        logs.read(mp)
    one_line(e, f"reading {suffix} logs needs the [logs] extra: pip install 'uvms-jax[logs]'")


# --- the real Hinsdale trials ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def hinsdale():
    if not HINSDALE.is_dir():
        pytest.skip(f"{HINSDALE_REL} absent: the real-log checks need the shared data beside the "
                    "checkout (a user's checkout has none)")
    return logs.read(HINSDALE_MAP, data_root=HINSDALE, n_joints=N_J)


def test_hinsdale_reads_all_six_trials(hinsdale):
    assert [e.name for e in hinsdale] == ["traj024-2", "traj019-3", "traj_alt_001-0", "traj_alt_001-2",
                                          "traj_alt_008-0", "traj_alt_008-2"]
    for e in hinsdale:
        assert set(e.signals) == {"position", "quat", "quat.imu", "omega", "accel", "q", "qd"}
        for k, s in e.signals.items():
            assert np.all(np.diff(s.t) > 0), (e.name, k)
            assert np.all(np.isfinite(s.y)), (e.name, k)
        for k in ("quat", "quat.imu"):
            np.testing.assert_allclose(np.linalg.norm(e[k].y, axis=1), 1.0, atol=1e-12)
            assert e[k].y[0, 0] >= 0 and np.all(np.einsum("ij,ij->i", e[k].y[1:], e[k].y[:-1]) > 0)
        assert 0.0 <= e["q"].y.min() and e["q"].y.max() <= 6.3          # the preset's URDF ranges


def test_hinsdale_makes_physical_sense(hinsdale):
    """Mocap and IMU roll/pitch agree after the conversion to NED/FRD; the free, slightly light
    vehicle rises (NED z decreases); the accelerometer reads -g on FRD z at rest."""
    for e in hinsdale:
        imu, mocap = e["quat.imu"], e["quat"]
        rp_imu = units.quat_to_euler(imu.y)[:, :2]
        rp_mocap = units.quat_to_euler(mocap.at(imu.t))[:, :2]
        d = np.degrees(rp_mocap - rp_imu)
        assert np.all(np.median(np.abs(d), axis=0) < 2.5), (e.name, np.median(np.abs(d), axis=0))
        assert np.all(np.percentile(np.abs(d), 95, axis=0) < 4.0), e.name
        z = e["position"].y[:, 2]
        assert z[-1] < z[0] - 0.1, (e.name, z[0], z[-1])
        acc = e["accel"].y
        assert -10.3 < np.median(acc[:, 2]) < -9.3, e.name
        # the gyro and the IMU attitude agree: roll rate ~ d(roll)/dt for small angles
        t0, t1 = imu.t[0], imu.t[-1]
        roll = np.unwrap(units.quat_to_euler(imu.y)[:, 0])
        integrated = np.concatenate([[0], np.cumsum(np.diff(imu.t) * e["omega"].at(imu.t)[1:, 0])])
        assert np.abs((integrated - (roll - roll[0]))).max() < np.radians(5), (e.name, t0, t1)


def _yaml_lists(path):
    """{key: [numbers]} of the commanded-move yaml files (flat lists only; no yaml package)."""
    out, key = {}, None
    for line in path.read_text().splitlines():
        if line.startswith("- ") and key:
            out[key].append(float(line[2:]))
        elif line.endswith(":"):
            key = line[:-1]
            out[key] = []
        else:
            key = None
    return out


def test_hinsdale_joints_follow_the_commanded_moves(hinsdale):
    """The map's joint columns (e, d, c, b, raw Reach values) start and end where the commanded
    quintic moves do (yaml start_pos / end_pos in the order a, b, c, d, e): the columns are
    the preset's joints in its order, with no offset."""
    data = HINSDALE.parent
    for e in hinsdale:
        if e.name.startswith("traj_alt_"):
            code = e.name[len("traj_alt_"):]
            path = data / "combo_traj_yaml_files_otherhome" / f"traj{code[:3]}" / f"traj{code}.yaml"
        else:
            path = data / "combo_traj_yaml_files_fullrange2" / e.name.split("-")[0] / f"{e.name}.yaml"
        move = _yaml_lists(path)
        start, end = (np.asarray(move[k])[[4, 3, 2, 1]] for k in ("start_pos", "end_pos"))
        np.testing.assert_allclose(e["q"].y[0], start, atol=0.1, err_msg=e.name)
        np.testing.assert_allclose(e["q"].y[-1], end, atol=0.15, err_msg=e.name)
