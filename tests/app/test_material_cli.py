"""pancoat material: the CLI over the single-particle helpers (text, JSON, plot, exit 2)."""
import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "core"))
from test_material_tests import synthetic_curve  # noqa: E402

from pancoat.cli import main  # noqa: E402


def test_indentation_json_and_plot(tmp_path, capsys):
    h, p = synthetic_curve(3.0e9, 4e7, noise=0.001, seed=1)
    f = tmp_path / "curve.csv"
    f.write_text("depth_nm,load_mN\n" + "\n".join(f"{a * 1e9:.7g},{b * 1e3:.7g}" for a, b in zip(h, p)))
    png = tmp_path / "fit.png"
    assert main(["material", "indentation", str(f), "--json", "--plot", str(png)]) == 0
    d = json.loads(capsys.readouterr().out)
    e = d["keys"]["material.youngs_modulus"]
    assert e["value"] == pytest.approx(3.0e9, rel=0.02) and 0 < e["sd"] < 0.01 * e["value"]
    assert d["hardness"]["value"] == pytest.approx(4e7, rel=0.02)
    assert png.stat().st_size > 10_000
    assert main(["material", "indentation", str(f)]) == 0
    out = capsys.readouterr().out
    assert "material.youngs_modulus = " in out and "hardness H = " in out


def test_drop_text_and_refusals(tmp_path, capsys):
    f = tmp_path / "drops.csv"
    f.write_text("drop_mm,rebound_mm\n100,49\n100,51\n200,98\n")
    assert main(["material", "drop", str(f)]) == 0
    assert "material.restitution = 0.7047" in capsys.readouterr().out
    assert main(["material", "drop", str(tmp_path / "none.csv")]) == 2
    assert "cannot read" in capsys.readouterr().err
    f.write_text("drop_mm,rebound_mm\n100,49\n100,abc\n")
    assert main(["material", "drop", str(f)]) == 2
    assert "line 3" in capsys.readouterr().err
    assert main(["material", "indentation", str(f), "--indenter", "cube"]) == 2
