"""Regression tests for the data-loader and output-file findings of issue 11.

Each test reproduces one observed failure exactly (the file or command of the finding) and states
what the old code did, so it fails on that code.
"""

from __future__ import annotations

import io
import os
import pickle
import stat
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

import dsmotion.data.io as dio
from dsmotion._files import atomic_write_text, current_umask
from dsmotion.cli import main
from dsmotion.data import load_csv, load_lasa, load_npz, save_csv, save_npz
from dsmotion.errors import DemonstrationError, InvalidInputError

RNG = np.random.default_rng(11)


def _npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, a)
    return buf.getvalue()


def _zip(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    return path


# ---------------------------------------------------------------- F3: a huge index
def test_f3_huge_npz_index_is_rejected_at_once(tmp_path):
    # Old code: n = max(index) + 1 and a list of every missing key -> ~60 MB/s, forever.
    p = tmp_path / "h.npz"
    np.savez(p, positions_0=RNG.random((5, 2)), positions_1000000000000=RNG.random((5, 2)), dt=0.1)
    t0 = time.perf_counter()
    with pytest.raises(
        DemonstrationError,
        match=r"key 'positions_1000000000000': index 1000000000000 "
        r"is out of range; at most 10000 demonstrations",
    ):
        load_npz(p)
    assert time.perf_counter() - t0 < 2.0


def test_f3_cli_fit_on_the_huge_index_file(tmp_path, capsys):
    p = tmp_path / "h.npz"
    np.savez(p, positions_0=RNG.random((5, 2)), positions_1000000000000=RNG.random((5, 2)), dt=0.1)
    out = tmp_path / "m.json"
    t0 = time.perf_counter()
    assert main(["fit", str(p), "--method", "linear", "--out", str(out)]) == 2
    assert time.perf_counter() - t0 < 10.0
    assert "positions_1000000000000" in capsys.readouterr().err
    assert not out.exists()


def test_gaps_are_listed_without_walking_the_whole_range(tmp_path, monkeypatch):
    p = tmp_path / "g.npz"
    np.savez(p, positions_0=RNG.random((5, 2)), positions_9999=RNG.random((5, 2)), dt=0.1)
    with pytest.raises(
        DemonstrationError,
        match=r"missing positions_1, positions_2, positions_3, "
        r"positions_4, positions_5, \.\.\.",
    ):
        load_npz(p)
    monkeypatch.setattr(dio, "MAX_DEMOS", 5)
    p2 = tmp_path / "g2.npz"
    np.savez(p2, positions_0=RNG.random((5, 2)), positions_5=RNG.random((5, 2)), dt=0.1)
    with pytest.raises(
        DemonstrationError, match=r"'positions_5': index 5 is out of range; at most 5"
    ):
        load_npz(p2)


def test_member_count_is_capped(tmp_path, monkeypatch):
    monkeypatch.setattr(dio, "MAX_DEMOS", 2)  # at most 3 * 2 + 3 = 9 members
    p = tmp_path / "many.npz"
    np.savez(
        p,
        **{f"positions_{i}": RNG.random((3, 2)) for i in range(4)},
        dt=0.1,
        **{f"times_{i}": np.arange(3.0) for i in range(4)},
        **{f"velocities_{i}": RNG.random((3, 2)) for i in range(4)},
    )
    with pytest.raises(
        DemonstrationError, match="the archive has 13 members; at most 9 are allowed"
    ):
        load_npz(p)


# ---------------------------------------------------------------- F7: two keys for one index
def test_f7_positions_0_and_positions_00_name_both_keys(tmp_path):
    # Old code: both mapped to index 0 in a dict, one silently dropped -> 1 demonstration.
    p = tmp_path / "f7.npz"
    np.savez(p, positions_0=RNG.random((5, 2)), positions_00=RNG.random((5, 2)), dt=0.1)
    with pytest.raises(
        DemonstrationError, match="keys 'positions_0' and 'positions_00' both name demonstration 0"
    ):
        load_npz(p)
    np.savez(p, positions_0=RNG.random((5, 2)), times_0=np.arange(5.0), times_000=np.arange(5.0))
    with pytest.raises(DemonstrationError, match="'times_0' and 'times_000'"):
        load_npz(p)


def test_duplicate_member_names_in_the_zip(tmp_path):
    p = tmp_path / "dup.npz"
    with pytest.warns(UserWarning, match="Duplicate name"):
        _zip(
            p,
            {
                "positions_0.npy": _npy_bytes(RNG.random((4, 2))),
                "dt.npy": _npy_bytes(np.float64(0.1)),
            },
        )
        with zipfile.ZipFile(p, "a") as z:
            z.writestr("positions_0.npy", _npy_bytes(RNG.random((4, 2))))
    with pytest.raises(DemonstrationError, match="member 'positions_0.npy' appears twice"):
        load_npz(p)


# ---------------------------------------------------------------- dt = "abc"
def test_npz_string_dt_names_dt(tmp_path):
    # Old code: a bare ValueError "could not convert string to float: 'abc'".
    p = tmp_path / "dt.npz"
    np.savez(p, positions_0=RNG.random((5, 2)), dt="abc")
    with pytest.raises(
        DemonstrationError,
        match=r"dt.npz: 'dt' must be a positive number, got a <U3 "
        r"array \['abc'\]",
    ):
        load_npz(p)
    np.savez(p, positions_0=RNG.random((5, 2)), dt=-1.0)
    with pytest.raises(DemonstrationError, match="'dt': dt must be a positive finite number"):
        load_npz(p)
    np.savez(p, positions_0=RNG.random((5, 2)), dt=[0.1, 0.2])
    with pytest.raises(DemonstrationError, match=r"'dt' must be a scalar, got shape \(2,\)"):
        load_npz(p)


# ---------------------------------------------------------------- corrupt members
def test_corrupt_npy_header_is_a_typed_error(tmp_path):
    # Old code: tokenize.TokenError ('EOF in multi-line statement') escaped from np.load.
    raw = _npy_bytes(RNG.random((5, 2)))
    i = raw.find(b"(5, 2)")
    bad = raw[: i + 5] + b" " + raw[i + 6 :]  # '(5, 2 ': an unterminated tuple, CRC consistent
    p = _zip(tmp_path / "tok.npz", {"positions_0.npy": bad, "dt.npy": _npy_bytes(np.float64(0.1))})
    with pytest.raises(
        DemonstrationError,
        match=r"member 'positions_0.npy': has a corrupt .npy header "
        r"\(TokenError",
    ):
        load_npz(p)


def test_corrupt_member_data_is_a_typed_error(tmp_path):
    p = tmp_path / "crc.npz"
    np.savez(p, positions_0=RNG.random((50, 2)), dt=0.1)
    b = bytearray(p.read_bytes())
    i = b.find(b"{'descr'") + 200  # inside the array data of the stored member
    b[i] ^= 0xFF
    p.write_bytes(bytes(b))
    with pytest.raises(
        DemonstrationError,
        match=r"member 'positions_0.npy': is corrupt \(BadZipFile: "
        r"Bad CRC-32",
    ):
        load_npz(p)


def test_header_claiming_a_huge_shape_allocates_nothing(tmp_path):
    # 160 data bytes under a header claiming 16 TB: rejected from the header, nothing allocated.
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": "<f8", "fortran_order": False, "shape": (1000000000000, 2)}
    )
    bad = buf.getvalue() + RNG.random((10, 2)).tobytes()
    p = _zip(tmp_path / "big.npz", {"positions_0.npy": bad, "dt.npy": _npy_bytes(np.float64(0.1))})
    with pytest.raises(
        DemonstrationError,
        match=r"is truncated or corrupt: its header says shape "
        r"\(1000000000000, 2\) of float64 \(16000000000000 bytes\)"
        r" but the member holds 160 data bytes",
    ):
        load_npz(p)


@pytest.mark.parametrize("payload", ["object_member", "pickle_file"])
def test_pickle_is_never_loaded(tmp_path, payload):
    marker = tmp_path / "pwned"

    class Boom:
        def __reduce__(self):
            return (Path.touch, (marker,))

    if payload == "object_member":
        buf = io.BytesIO()
        np.save(buf, np.array([Boom()], dtype=object), allow_pickle=True)
        p = _zip(tmp_path / "obj.npz", {"positions_0.npy": buf.getvalue()})
        match = r"member 'positions_0.npy': holds Python objects \(pickled data\), which dsmotion"
    else:
        p = tmp_path / "pickle.npz"
        p.write_bytes(pickle.dumps(Boom()))
        match = "not a readable .npz archive: the file is not a zip archive"
    with pytest.raises(DemonstrationError, match=match) as info:
        load_npz(p)
    assert not marker.exists()
    assert "allow_pickle" not in str(info.value)


def test_non_zip_npz_says_so_not_pickled_data(tmp_path):
    # Old code: "This file contains pickled (object) data ... allow_pickle=" for any non-zip bytes.
    p = tmp_path / "nz.npz"
    p.write_bytes(b"hello world this is not a zip file")
    with pytest.raises(
        DemonstrationError, match="not a readable .npz archive: the file is not a zip archive"
    ) as info:
        load_npz(p)
    assert "pickle" not in str(info.value)
    p2 = tmp_path / "single.npz"
    p2.write_bytes(_npy_bytes(np.zeros(3)))
    with pytest.raises(DemonstrationError, match="single-array .npy file, not a zip archive"):
        load_npz(p2)


def test_npz_size_cap(tmp_path, monkeypatch):
    p = tmp_path / "d.npz"
    save_npz(load_lasa("Angle")[:1], p)
    monkeypatch.setattr(dio, "MAX_NPZ_BYTES", 1000)
    with pytest.raises(DemonstrationError, match="more than the NPZ limit of 1000 bytes"):
        load_npz(p)


def test_npz_written_by_save_npz_and_fortran_order_still_load(tmp_path):
    demos = load_lasa("Angle")[:2]
    for compressed in (True, False):
        p = tmp_path / f"d{compressed}.npz"
        save_npz(demos, p, compressed=compressed)
        back = load_npz(p)
        np.testing.assert_array_equal(back[1].positions, demos[1].positions)
        assert back.labels == demos.labels
    x = np.asfortranarray(RNG.random((6, 3)))
    np.savez(tmp_path / "f.npz", positions_0=x, dt=0.1, labels=np.array([b"bytes-label"]))
    back = load_npz(tmp_path / "f.npz")
    np.testing.assert_array_equal(back[0].positions, x)
    assert back.labels == ("bytes-label",)


# ---------------------------------------------------------------- CSV
def test_csv_with_utf8_bom_is_accepted(tmp_path):
    # Old code: "unknown column '\ufeffdemo'".
    p = tmp_path / "bom.csv"
    p.write_bytes(b"\xef\xbb\xbfdemo,t,x1\n0,0,1\n0,1,0\n")
    demos = load_csv(p)
    assert demos.n_demos == 1 and demos.labels == ("0",)
    p.write_bytes(b"\xef\xbb\xbf# goal: 0\r\ndemo,t,x1\r\n0,0,1\r\n0,1,0\r\n")
    np.testing.assert_array_equal(load_csv(p).goal, [0.0])


def test_csv_quoted_newline_names_the_right_line(tmp_path):
    # Old code: "line 4" (it counted records, not lines); the bad value is on the record of line 6.
    p = tmp_path / "qn.csv"
    p.write_text('demo,t,x1\n"a\nb",0,1\n"a\nb",1,0\n"a\nb",2,x\n')
    with pytest.raises(
        DemonstrationError,
        match=r"qn.csv: line 6 \(a quoted field runs to line 7\), "
        r"column 'x1' \(demo 'a\\nb'\): not a number: 'x'",
    ):
        load_csv(p)
    p.write_text('# c\n\ndemo,t,x1\n"a\nb",0,1\n"a\nb",1,0\nq,2\n')
    with pytest.raises(DemonstrationError, match=r"line 8: expected 3 fields, got 2"):
        load_csv(p)


def test_csv_unterminated_quote_and_bad_bytes(tmp_path):
    p = tmp_path / "q.csv"
    p.write_text('demo,t,x1\na,0,1\n"a,1,0\na,2,0\n')
    with pytest.raises(
        DemonstrationError,
        match=r"line 3 \(a quoted field runs to line 4\): "
        r"malformed CSV",
    ):
        load_csv(p)
    p.write_bytes(b"demo,t,x1\na,0,1\na,1,\xff\n")
    with pytest.raises(DemonstrationError, match=r"line 3: not UTF-8 text"):
        load_csv(p)


def test_csv_size_cap(tmp_path, monkeypatch):
    p = tmp_path / "big.csv"
    save_csv(load_lasa("Angle")[:1], p)
    monkeypatch.setattr(dio, "MAX_CSV_BYTES", 100)
    with pytest.raises(DemonstrationError, match="more than the CSV limit of 100 bytes"):
        load_csv(p)


# ---------------------------------------------------------------- --out
def test_failed_fit_into_new_folders_leaves_nothing(tmp_path, monkeypatch, capsys):
    # Old code: mkdir(parents=True) before fitting, so a failing fit left new/a/b behind.
    monkeypatch.chdir(tmp_path)
    assert main(["fit", "missing.csv", "--method", "linear", "--out", "new/a/b/m.json"]) == 2
    assert not (tmp_path / "new").exists()
    assert main(["fit", "Angle", "--method", "linear", "--out", "new/a/b/m.json"]) == 2
    assert "folder 'new/a/b' does not exist (create it first)" in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == []


def test_out_into_a_nonexistent_root_folder_is_an_error(tmp_path, capsys):
    target = Path("/nonexistent-dsmotion-test/x.json")
    assert not target.parent.exists()
    assert main(["fit", "Angle", "--method", "linear", "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert "folder '/nonexistent-dsmotion-test' does not exist" in err
    assert not target.parent.exists()


def test_failed_fit_leaves_no_model_file(tmp_path, monkeypatch):
    from dsmotion.learners import linear

    def boom(self, demos):
        raise DemonstrationError("boom")

    monkeypatch.setattr(linear.LinearBaseline, "fit", boom)
    out = tmp_path / "m.json"
    assert main(["fit", "Angle", "--method", "linear", "--out", str(out)]) == 2
    assert os.listdir(tmp_path) == []


def test_output_folder_created_by_a_failed_command_is_removed(tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "lasa", "--methods", "nope", "--out", str(out)]) == 2
    assert not out.exists()
    nested = tmp_path / "no" / "such" / "dir"
    assert main(["bench", "lasa", "--methods", "linear", "--out", str(nested)]) == 2
    assert "parent folder" in capsys.readouterr().err and not (tmp_path / "no").exists()


# ---------------------------------------------------------------- umask
def test_written_files_honour_the_umask(tmp_path):
    # Old code: tempfile.mkstemp's 0600 was carried over by os.replace, whatever the umask.
    old = os.umask(0o027)
    try:
        assert current_umask() == 0o027
        p = tmp_path / "a.csv"
        save_csv(load_lasa("Angle")[:1], p)
        assert stat.S_IMODE(os.stat(p).st_mode) == 0o640
        os.umask(0o002)
        q = tmp_path / "b.txt"
        atomic_write_text(q, "x")
        assert stat.S_IMODE(os.stat(q).st_mode) == 0o664
        # Replacing a file keeps that file's mode (as an editor does).
        os.chmod(p, 0o600)
        save_csv(load_lasa("Angle")[:1], p)
        assert stat.S_IMODE(os.stat(p).st_mode) == 0o600
    finally:
        os.umask(old)
    assert sorted(os.listdir(tmp_path)) == ["a.csv", "b.txt"]


def test_bad_call_arguments_stay_invalid_input(tmp_path):
    p = tmp_path / "n.npz"
    np.savez(p, positions_0=RNG.random((4, 2)))
    with pytest.raises(InvalidInputError, match="dt must be a positive"):
        load_npz(p, dt="abc")


def test_csv_huge_column_number_is_rejected_at_once(tmp_path):
    # Found by scripts/fuzz.py (case 1:1292): the header 'x49486850611' made the gap check list
    # x1 .. x49486850611 (a hang, growing memory).
    p = tmp_path / "wide.csv"
    p.write_text("demo,t,x49486850611\nd0,0.8,-0.0089\nd0,1.0,-0.0\n")
    t0 = time.perf_counter()
    with pytest.raises(DemonstrationError, match="unknown column 'x49486850611'"):
        load_csv(p)  # more than 9 digits: not a position column
    p.write_text("demo,t,x999999999\nd0,0.8,-0.0089\nd0,1.0,-0.0\n")
    with pytest.raises(
        DemonstrationError,
        match=r"x1..x999999999 without gaps; missing "
        r"\['x1', 'x2', 'x3', 'x4', 'x5'\]",
    ):
        load_csv(p)
    assert time.perf_counter() - t0 < 2.0
    p.write_text("demo,t,x" + "9" * 5000 + "\nd0,0,1\nd0,1,0\n")  # beyond int()'s digit limit
    with pytest.raises(DemonstrationError, match="unknown column 'x999"):
        load_csv(p)


def test_csv_two_names_for_one_column_index(tmp_path):
    p = tmp_path / "x01.csv"
    p.write_text("demo,t,x1,x01\na,0,1,2\na,1,0,0\n")
    with pytest.raises(DemonstrationError, match="columns 'x1' and 'x01' both name x1"):
        load_csv(p)
