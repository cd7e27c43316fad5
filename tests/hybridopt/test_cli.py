"""The command line: solve → inspect → verify on a small RABBIT library, and clean errors for bad input."""

from __future__ import annotations

from pathlib import Path

from hybridopt.cli import main
from tests import ROOT


def test_solve_inspect_verify(tmp_path: Path, capsys):
    out = tmp_path / "walk.h5"
    assert main(["solve", str(ROOT / "robots/rabbit/walk.yaml"), "-o", str(out), "--speeds", "0.5", "0.6"]) == 0
    printed = capsys.readouterr().out
    assert "Solve_Succeeded" in printed and f"wrote {out}" in printed
    assert main(["inspect", str(out)]) == 0
    table = capsys.readouterr().out
    assert "v0_500" in table and "v0_600" in table
    assert main(["verify", str(out)]) == 0
    assert "2/2 gaits pass" in capsys.readouterr().out


def test_bad_problem_file_exits_2_with_a_message(tmp_path: Path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nrobot: [\n")
    assert main(["solve", str(bad), "-o", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "not valid YAML" in err


def test_wrong_schema_library_exits_2(tmp_path: Path, capsys):
    import h5py

    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f.attrs["schema"] = "someone.else"
    assert main(["inspect", str(path)]) == 2
    assert "schema" in capsys.readouterr().err
