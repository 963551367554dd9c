"""``quadhinf flights``: CSV files and figures of the embedded campaign."""

import matplotlib.image as mpimg
import numpy as np
from quadhinf.cli import main
from quadhinf.datasets import paper_flights
from quadhinf.io import read_csv


def test_flights_writes_csv_and_figure(tmp_path, capsys):
    out = tmp_path / "fl"
    assert main(["flights", "--axis", "pitch", "--out", str(out), "--seed", "1"]) == 0
    csvs = sorted(out.glob("pitch-*.csv"))
    assert len(csvs) == 8 and not list(out.glob("roll-*"))
    png = out / "flights_pitch.png"
    img = mpimg.imread(png)
    assert img.ndim == 3 and img.shape[0] > 600 and img.shape[1] > 600
    back = read_csv(out / "pitch-1.csv")
    ref = paper_flights("pitch", seed=1)[0]
    assert back.axis == "pitch" and len(back) == len(ref)
    assert np.allclose(back.output, ref.output, rtol=1e-8, atol=1e-12)
    assert "flights_pitch.png" in capsys.readouterr().out


def test_flights_bad_arguments(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["flights", "--out", str(f), "--axis", "roll"]) == 1
    assert "not a folder" in capsys.readouterr().err
    assert main(["flights", "--seed", "-1", "--out", str(tmp_path / "x")]) == 1
    assert "seed" in capsys.readouterr().err
