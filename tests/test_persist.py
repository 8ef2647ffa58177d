"""The supervisor's failure state on disk: same run restored, another run or junk ignored."""

import os

from ftc_core.detector import Detection
from ftc_ros import persist


def test_round_trip_and_same_run_only(tmp_path):
    path = str(tmp_path / "ftc" / "s.json")
    rec = [Detection(4, 2.51, 3.8e-3, 1.9e-3, "free_swinging")]
    persist.save(path, rec, 4.0)
    got = persist.load(path)
    assert got.faults == tuple(rec) and got.last_t == 4.0
    assert persist.restorable(got, 5.2, 30.0)          # the run went on: restore
    assert not persist.restorable(got, 0.0, 30.0)      # a new run (before the failure)
    assert not persist.restorable(got, 40.0, 30.0)     # far after the last sample seen
    assert not os.listdir(tmp_path / "ftc") == []      # written atomically, no temp left
    assert [f for f in os.listdir(tmp_path / "ftc") if f.endswith(".tmp")] == []


def test_unreadable_records_are_none(tmp_path):
    p = tmp_path / "s.json"
    assert persist.load(str(p)) is None                 # missing
    for junk in ("", "{", "[]", '{"faults": 3, "last_t": 1}',
                 '{"faults": [{"joint": "joint_5"}], "last_t": 1}',
                 '{"faults": [{"joint": "joint_9", "time": 1, "mode": "x"}], "last_t": 1}',
                 '{"faults": [{"joint": "joint_5", "time": "nan", "mode": "x"}], "last_t": 1}',
                 '{"faults": [], "last_t": "nan"}'):
        p.write_text(junk)
        assert persist.load(str(p)) is None, junk
    assert not persist.restorable(None, 1.0, 30.0)


def test_default_path():
    env = {"ROS_HOME": "/r", "ROS_DOMAIN_ID": "7"}
    assert persist.default_state_path("auto", env) == "/r/ftc/supervisor_domain7.json"
    assert persist.default_state_path("", env) is None
    assert persist.default_state_path("/x/y.json", env) == "/x/y.json"
