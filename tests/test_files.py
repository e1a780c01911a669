"""Atomic files: a kill mid-write leaves the old file, and its temporary file is cleaned up later."""

import os
import subprocess
import sys

import pytest

from rip_gym.files import atomic_open, stale_temporaries


def test_a_killed_writer_leaves_the_old_file_and_the_next_write_removes_its_temporary(tmp_path):
    target = tmp_path / "results.json"
    target.write_text("old\n")
    code = (
        "import os, sys; from rip_gym.files import atomic_open\n"
        "with atomic_open(sys.argv[1]) as f:\n"
        "    f.write(b'half'); f.flush(); os.kill(os.getpid(), 9)\n"
    )
    out = subprocess.run([sys.executable, "-c", code, str(target)])
    assert out.returncode == -9
    assert target.read_text() == "old\n"
    left = list(tmp_path.glob(".results.json.*.tmp"))
    assert len(left) == 1 and stale_temporaries(target) == left
    with atomic_open(target) as f:
        f.write(b"new\n")
    assert target.read_text() == "new\n"
    assert list(tmp_path.glob(".*.tmp")) == []


def test_a_live_writers_temporary_is_left_alone(tmp_path):
    target = tmp_path / "a.txt"
    mine = tmp_path / f".a.txt.{os.getpid()}.deadbeef.tmp"  # as if another thread of ours were writing
    mine.write_bytes(b"in progress")
    with atomic_open(target) as f:
        f.write(b"x")
    assert mine.exists() and stale_temporaries(target) == []


def test_a_failed_write_names_the_file_asked_for_not_the_temporary_one(tmp_path):
    target = tmp_path / "report.json"
    (target / "inside").mkdir(parents=True)  # a folder where the file should go
    with pytest.raises(IsADirectoryError) as caught:
        with atomic_open(target) as f:
            f.write(b"{}\n")
    assert str(caught.value) == f"[Errno 21] Is a directory: '{target}'"
    assert list(tmp_path.glob(".*.tmp")) == []
