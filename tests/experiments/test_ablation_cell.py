"""ablation.validation_cell counts the last iterate: its best is over every validated snapshot, the final
validation after the loop included (the last loop row's best_val_return is from before it)."""

import json

from flysquirrel.experiments.ablation import validation_cell


def _training(folder, *, final_val: float, with_best: bool):
    folder.mkdir()
    # validated at iterations 0, 10, 20 (base 50.0); the loop's best so far: 50.3 at iteration 10
    rows = [(0, 50.0), (10, 50.3), (20, 50.3)]
    (folder / "metrics.csv").write_text("iteration,best_val_return\n" + "".join(f"{i},{v}\n" for i, v in rows))
    last = {"best_val_return": 50.3, "best_iteration": 10.0, "val_return": 50.2}
    summary = {"last": last, "final_validation": {"val_return": final_val},
               "policy": {"snapshot": "best", "iteration": 30 if final_val > 50.3 else 10,
                          "val_return": max(final_val, 50.3)}}
    if with_best:
        summary["best"] = {"iteration": summary["policy"]["iteration"], "val_return": summary["policy"]["val_return"]}
    (folder / "summary.json").write_text(json.dumps(summary))
    return folder


def test_the_final_iterate_counts_as_the_best(tmp_path):
    # the final validation (iteration 30) returns 50.5 > the loop's best 50.3: best - base = +0.500 at 30
    one = _training(tmp_path / "a", final_val=50.5, with_best=True)
    assert validation_cell([one]) == "+0.500 / +0.500 (30)"
    # an older run without summary["best"]: the chosen best snapshot says the same
    old = _training(tmp_path / "b", final_val=50.5, with_best=False)
    assert validation_cell([old]) == "+0.500 / +0.500 (30)"


def test_a_loop_snapshot_stays_the_best_when_the_last_is_worse(tmp_path):
    # final 50.1 < 50.3: best +0.300 at iteration 10, last +0.100
    one = _training(tmp_path / "a", final_val=50.1, with_best=True)
    assert validation_cell([one]) == "+0.300 / +0.100 (10)"
