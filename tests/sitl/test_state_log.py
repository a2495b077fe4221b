"""The plant's state log (``sitl_plant/state_log.py``): what is written reads back exactly, a
torn last record (a killed writer) is dropped, and a file that is not a state log is refused."""

import numpy as np
import pytest

from sitl_plant.state_log import StateLog, read_state_log


def _write(path, n: int) -> np.ndarray:
    log = StateLog(path, "six_dof", "test", 4000, ("a", "b", "c"), ("u1", "u2"))
    rows = []
    for k in range(n):
        x, u = np.array([k, -k, 0.1 * k]), np.array([1e-9 * k, np.pi])
        log.write(4000 * k, x, u)
        rows.append([4000 * k, *x, *u])
    log.close()
    return np.array(rows)


def test_every_state_reads_back_bit_for_bit_with_its_columns(tmp_path):
    want = _write(tmp_path / "s.log", 300)
    header, rows = read_state_log(tmp_path / "s.log")
    assert header["columns"] == ["t_us", "a", "b", "c", "u_u1", "u_u2"]
    assert header["period_us"] == 4000 and header["model"] == "six_dof"
    assert np.array_equal(rows, want)


def test_a_torn_last_record_is_dropped(tmp_path):
    path = tmp_path / "s.log"
    want = _write(path, 10)
    path.write_bytes(path.read_bytes()[:-5])  # killed in the middle of the last record
    _, rows = read_state_log(path)
    assert np.array_equal(rows, want[:9])


def test_a_file_that_is_not_a_state_log_is_refused(tmp_path):
    (tmp_path / "x").write_bytes(b"\xfd\x09garbage\n" + bytes(64))
    with pytest.raises(ValueError, match="not a heli-sitl state log"):
        read_state_log(tmp_path / "x")
