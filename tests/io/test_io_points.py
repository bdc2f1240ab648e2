"""Points CSV and index CSV readers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from musdisc.errors import MalformedFileError, MissingFileError, UnitsError
from musdisc.io import read_points_csv
from musdisc.io.points import read_index_csv


def write(tmp_path: Path, text: str, name: str = "p.csv") -> Path:
    f = tmp_path / name
    f.write_text(text)
    return f


def test_header_comments_and_units(tmp_path: Path):
    f = write(tmp_path, "# digitised on the pelvis\n# units: mm\nx,y,z\n1,2,3\n\n4, 5, 6.5\n")
    np.testing.assert_allclose(read_points_csv(f, "mm"), [[0.001, 0.002, 0.003], [0.004, 0.005, 0.0065]])


def test_plain_and_whitespace_separated(tmp_path: Path):
    f = write(tmp_path, "0.1 0.2 0.3\n0.4\t0.5\t0.6\n")
    pts = read_points_csv(f, "m")
    assert pts.shape == (2, 3) and pts.dtype == np.float64
    np.testing.assert_allclose(pts[1], [0.4, 0.5, 0.6])


def test_units_comment_must_agree(tmp_path: Path):
    f = write(tmp_path, "x,y,z\n# units: mm\n1,2,3\n")
    with pytest.raises(UnitsError, match=r"p\.csv: line 2: .*'# units: mm'.*declared as 'm'"):
        read_points_csv(f, "m")
    f = write(tmp_path, "# units: inch\n1,2,3\n")
    with pytest.raises(UnitsError, match="line 1: unknown units"):
        read_points_csv(f, "mm")


def test_bad_number_names_the_line(tmp_path: Path):
    f = write(tmp_path, "x,y,z\n1,2,3\n4,five,6\n")
    with pytest.raises(MalformedFileError, match=r"p\.csv: line 3: not a number"):
        read_points_csv(f, "mm")


def test_wrong_column_count_names_the_line(tmp_path: Path):
    f = write(tmp_path, "1,2,3\n# c\n1,2\n")
    with pytest.raises(MalformedFileError, match=r"line 3: expected 3 values \(x, y, z\), got 2"):
        read_points_csv(f, "mm")


def test_non_finite_and_empty(tmp_path: Path):
    with pytest.raises(MalformedFileError, match="line 1: NaN"):
        read_points_csv(write(tmp_path, "nan,1,2\n"), "mm")
    with pytest.raises(MalformedFileError, match="no points"):
        read_points_csv(write(tmp_path, "x,y,z\n# nothing\n"), "mm")


def test_missing_and_bad_units(tmp_path: Path):
    with pytest.raises(MissingFileError, match="nope.csv"):
        read_points_csv(tmp_path / "nope.csv", "mm")
    with pytest.raises(UnitsError, match="unknown units"):
        read_points_csv(write(tmp_path, "1,2,3\n"), "cm")


def test_index_csv(tmp_path: Path):
    f = write(tmp_path, "face\n# top\n1, 2 3\n4\n", "f.csv")
    np.testing.assert_array_equal(read_index_csv(f), [1, 2, 3, 4])
    with pytest.raises(MalformedFileError, match=r"f\.csv: line 2"):
        read_index_csv(write(tmp_path, "1\n2.5\n", "f.csv"))
    with pytest.raises(MalformedFileError, match="line 1: negative"):
        read_index_csv(write(tmp_path, "-1\n", "f.csv"))
