"""The one atomic writer (``autopilot.mavlink.files.write_atomic``) every package saves with:
a write that fails leaves the old file as it was and no temporary file behind; the new file
keeps the old one's mode; bytes, text and a writer function give the same file."""

import os

import pytest

from autopilot.mavlink.files import write_atomic


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "params.txt"
    path.write_text("OLD 1\n")

    def half_then_fail(f):
        f.write(b"NEW 2\nTRUNC")
        raise RuntimeError("disk gone")

    with pytest.raises(RuntimeError, match="disk gone"):
        write_atomic(path, half_then_fail)
    assert path.read_text() == "OLD 1\n"
    assert os.listdir(tmp_path) == ["params.txt"]


def test_the_new_file_keeps_the_mode_of_the_one_it_replaces(tmp_path):
    path = tmp_path / "mission.plan"
    path.write_text("{}")
    path.chmod(0o600)
    write_atomic(path, "{\"a\": 1}\n", durable=True)
    assert path.stat().st_mode & 0o777 == 0o600
    fresh = write_atomic(tmp_path / "new.plan", b"x")
    assert fresh.stat().st_mode & 0o777 == 0o644


def test_bytes_text_and_a_writer_give_the_same_file(tmp_path):
    text = "A 1\nB 2.5\n"
    a = write_atomic(tmp_path / "a", text)
    b = write_atomic(tmp_path / "b", text.encode())
    c = write_atomic(tmp_path / "c", lambda f: f.write(text.encode()))
    assert a.read_bytes() == b.read_bytes() == c.read_bytes() == text.encode()
