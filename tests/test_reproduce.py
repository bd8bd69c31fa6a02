"""`flysquirrel reproduce` at smoke size: results, figures, report from results alone, refusing another run."""

import json

from flysquirrel.cli import main
from flysquirrel.commands.reproduce import write_report


def test_reproduce_smoke_end_to_end(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["reproduce", "--preset", "smoke", "--out", str(out)]) == 0
    assert str(out / "report.md") in capsys.readouterr().out
    sim = json.loads((out / "results" / "simulator.json").read_text())
    for t in ("2.0", "2.3", "2.6"):
        cell = sim["cells"][t]
        for mode in ("folded", "after-b", "open"):
            assert cell[mode]["nominal_coefs"]["decreased_velocity"] > 0
            assert cell[mode]["randomized"]["decreased_velocity"]["std"] >= 0
        # the wings opened at B brake more than folded ones, in every cell (SPEC §8)
        dv = {mode: cell[mode]["nominal_coefs"]["decreased_velocity"] for mode in ("folded", "after-b")}
        assert dv["after-b"] > dv["folded"]
        assert (out / "figures" / f"fig6-T{t}-folded.png").stat().st_size > 10_000
    # the report is rebuilt from the results files alone
    (out / "report.md").unlink()
    write_report(out)
    assert "| 2.6 |" in (out / "report.md").read_text()
    # a different run into the same folder is refused (exit 2), unless --force
    assert main(["reproduce", "--preset", "smoke", "--seed", "1", "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err
