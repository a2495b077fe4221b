"""Parameter files (gcs_tools.param_files): the formats MAVProxy and QGroundControl write, our
save format read back exactly, float32-aware differences, and the line and field a malformed
file's error names."""

import pytest

from gcs_tools.param_files import ParamFileError, diff_params, load_params, save_params


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


MAVPROXY_PARAMS = (
    "# saved by MAVProxy\n"
    "ATC_RAT_RLL_P    0.135000\n"
    "FENCE_ENABLE     1.000000   # on\n"
    "RTL_ALT,1500\n"
    "SERIAL0_BAUD     0x39\n"
    "\n"
)

QGC_PARAMS = (
    "# Onboard parameters for Vehicle 1\n"
    "#\n"
    "# Vehicle-Id Component-Id Name Value Type\n"
    "1\t1\tMPC_XY_VEL_MAX\t12.5\t9\n"
    "1\t1\tNAV_DLL_ACT\t2\t6\n"
)


def test_params_load_mavproxy_and_qgc_files(tmp_path):
    assert load_params(write(tmp_path, "a.parm", MAVPROXY_PARAMS)) == {
        "ATC_RAT_RLL_P": 0.135, "FENCE_ENABLE": 1.0, "RTL_ALT": 1500.0, "SERIAL0_BAUD": 57.0}
    assert load_params(write(tmp_path, "b.params", QGC_PARAMS)) == {
        "MPC_XY_VEL_MAX": 12.5, "NAV_DLL_ACT": 2.0}


def test_params_save_sorted_in_mavproxy_format_and_load_back_exactly(tmp_path):
    params = {"RTL_ALT": 1500.0, "ATC_RAT_RLL_P": 0.135, "H_COL_MAX_PITCH": 0.1 + 0.2,
              "A_VERY_LONG_NAME": -3.0}
    path = tmp_path / "out.parm"
    save_params(path, params)
    assert path.read_text().splitlines() == [
        "ATC_RAT_RLL_P    0.135000",
        "A_VERY_LONG_NAME -3.000000",
        "H_COL_MAX_PITCH  0.30000000000000004",  # %f would round it: the exact repr instead
        "RTL_ALT          1500.000000",
    ]
    assert load_params(path) == params


def test_diff_params_lists_changes_and_missing_names_by_name():
    vehicle = {"RTL_ALT": 1500.0, "ATC_RAT_RLL_P": 0.10000000149011612, "ONLY_VEHICLE": 1.0}
    file = {"RTL_ALT": 2000.0, "ATC_RAT_RLL_P": 0.1, "ONLY_FILE": 3.0}
    # 0.1 and its float32 (what PARAM_VALUE carried) are the same parameter value
    assert diff_params(vehicle, file) == [
        ("ONLY_FILE", None, 3.0), ("ONLY_VEHICLE", 1.0, None), ("RTL_ALT", 1500.0, 2000.0)]
    assert diff_params(file, file) == []


@pytest.mark.parametrize("text, line, field, reason", [
    ("RTL_ALT 1500\nTHIS_NAME_IS_TOO_LONG 1\n", 2, "name", "at most 16"),
    ("RTL_ALT abc\n", 1, "value", "'abc' is not a number"),
    ("# c\nRTL_ALT nan\n", 2, "value", "not a finite number"),
    ("RTL_ALT 1500 2\n", 1, None, "3 fields"),
    ("RTL_ALT 1500\nRTL_ALT 1600\n", 2, "name", "set again \\(first on line 1\\)"),
    ("RTL=ALT 15\n", 1, "name", "not a parameter name"),
    ("1\tx\tRTL_ALT\t15\t9\n", 1, "compid", "'x' is not an integer"),
], ids=["long-name", "non-numeric", "nan", "columns", "duplicate", "bad-name", "qgc-compid"])
def test_malformed_params_name_line_and_field(tmp_path, text, line, field, reason):
    path = write(tmp_path, "bad.parm", text)
    with pytest.raises(ParamFileError, match=reason) as err:
        load_params(path)
    assert (err.value.line, err.value.field) == (line, field)
    assert str(err.value).startswith(f"{path}:{line}: ")
