"""The command line: info on every bundled file, one-line errors with non-zero exit codes."""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import DATA, all_c3d_files

from mobilebody.cli import main


@pytest.mark.parametrize("path", all_c3d_files() + sorted(DATA.rglob("*.trc")), ids=lambda p: p.name)
def test_info_on_every_bundled_trial(path, capsys):
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert str(path) in out and "Hz" in out and "events" in out


def test_info_content(capsys):
    assert main(["info", str(DATA / "btkdata/PiG_Motion-FlatFoot-Full.c3d")]) == 0
    out = capsys.readouterr().out
    assert "100 Hz, frames 148-462 (315)" in out
    assert "plate 1: TYPE 2" in out and "body weight" in out
    assert "1.530 s  frame    154  Right Foot Strike" in out
    assert "Bodymass" in out and "47.5 kg" in out
    assert main(["info", str(DATA / "c3d-org/sample09/VER4C3D.c3d")]) == 0
    assert "LTIB" in capsys.readouterr().out


BAD = {
    "missing": None,
    "text": b"not a c3d\n" * 100,
    "short": b"\x02P",
    "truncated": (DATA / "btkdata/PiG_Motion3_FF.c3d").read_bytes()[:300_000],
}


@pytest.mark.parametrize("kind", BAD)
def test_bad_files_fail_cleanly(tmp_path, kind):
    path = tmp_path / f"{kind}.c3d"
    if BAD[kind] is not None:
        path.write_bytes(BAD[kind])
    result = subprocess.run([sys.executable, "-m", "mobilebody.cli", "info", str(path)], capture_output=True,
                            text=True)
    assert result.returncode == 1
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0], result.stderr


def test_usage_errors():
    assert main([]) == 2
    with pytest.raises(SystemExit) as info:
        main(["info"])
    assert info.value.code == 2
