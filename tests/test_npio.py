"""NumPy files from users: good ones load, bad ones raise InputError naming the file."""

import numpy as np
import pytest

from dgform.core.errors import InputError
from dgform.core.npio import read_archive, read_numpy


def test_reads_npy_and_npz(tmp_path):
    np.save(tmp_path / "a.npy", np.arange(3))
    np.savez(tmp_path / "b.npz", x=np.ones(2), y=np.zeros(1))
    assert read_numpy(tmp_path / "a.npy").tolist() == [0, 1, 2]
    assert sorted(read_archive(tmp_path / "b.npz", "an archive")) == ["x", "y"]


@pytest.mark.parametrize("content", [b"", b"not numpy at all", b"\x93NUMPY\x01\x00v\x00{'descr'"])
def test_garbage_and_truncated_files_name_the_file(tmp_path, content):
    bad = tmp_path / "bad.npy"
    bad.write_bytes(content)
    with pytest.raises(InputError, match="bad.npy"):
        read_numpy(bad)


def test_missing_file_and_wrong_kind(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        read_numpy(tmp_path / "nope.npy")
    np.save(tmp_path / "a.npy", np.arange(3))
    with pytest.raises(InputError, match="single .npy"):
        read_archive(tmp_path / "a.npy", "a trajectory archive")
