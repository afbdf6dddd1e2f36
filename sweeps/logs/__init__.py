"""Logs in: recorded experiments from the user's files as `uvms_jax.identify.data.Experiment`s
(channels in SI units, world NED, body FRD), for `uvms identify` (docs/formats.md#logs).

    read(map_path, data_root=None, n_joints=None, m_thrusters=None) -> [Experiment]
        through a map file (TOML, sweeps.logs.mapfile): CSV (one wide file or one per sensor),
        npz, ROS 2 bags (.db3, .mcap; `rosbags`), ArduSub DataFlash (.bin; `pymavlink`)
    read_file(path, n_joints=None, m_thrusters=None) -> Experiment
        a self-describing file without a map: our trajectory.npz (`uvms simulate`) or an
        `experiment_to_npz` file, the canonical wide CSV (`experiment_to_csv`), or an ArduSub
        .bin with the default messages (ATT, IMU, RCOU, BARO)
    experiment_to_npz(exp, path), experiment_to_csv(exp, path): write logs (tests, synthetic studies)

The ROS and DataFlash readers need the optional extra: pip install 'uvms-jax[logs]'.
Every bad input is a UsageError of one line naming the file and the field (sweeps.logs.checks).
"""

from __future__ import annotations

from pathlib import Path

from ..errors import UsageError
from .csv_reader import experiment_to_csv
from .mapfile import read_map as read
from .npz_reader import experiment_to_npz

__all__ = ["read", "read_file", "experiment_to_npz", "experiment_to_csv"]


def read_file(path, n_joints=None, m_thrusters=None):
    """One self-describing log file (module notes) as an Experiment named after the file."""
    p = Path(path)
    if p.suffix.lower() == ".toml":
        raise UsageError(f"{path}: is a map file: read it with sweeps.logs.read (uvms identify --logs)")
    if not (p.exists() or p.is_symlink()):
        raise UsageError(f"{path}: no such log file")
    if p.is_dir():
        raise UsageError(f"{path}: is a directory, not a log file")
    suffix = p.suffix.lower()
    if suffix == ".npz":
        from .npz_reader import read_npz
        return read_npz(p, n_joints, m_thrusters)
    if suffix in (".csv", ".txt"):
        from .csv_reader import read_wide
        return read_wide(p, n_joints, m_thrusters)
    if suffix == ".bin":
        from .dataflash_reader import read_default
        return read_default(p, n_joints, m_thrusters)
    raise UsageError(f"{path}: a {suffix or 'suffix-less'} log needs a map file (docs/formats.md#logs); "
                     "read without one: .npz (ours), .csv (the canonical wide layout), .bin (ArduSub)")
