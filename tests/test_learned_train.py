"""Training smoke test (heavy: CI skips it). Run with ``pytest -m heavy tests/test_learned_train.py``."""

import csv

import pytest


@pytest.mark.heavy
def test_quick_training_writes_resumable_checkpoints(tmp_path):
    pytest.importorskip("torch")
    from pedibench.learned.policy import NumpyPolicy, export_checkpoint
    from pedibench.learned.train import main

    log = tmp_path / "run"
    assert main(["--quick", "--log-dir", str(log)]) == 0
    rows = list(csv.DictReader(open(log / "progress.csv")))
    assert [int(r["iter"]) for r in rows] == [0, 1]
    assert {"ep_foot_tracking", "ep_termination", "err_mean_m", "level", "steps_per_s"} <= set(rows[0])
    assert main(["--quick", "--log-dir", str(log), "--resume", str(log / "latest.pt")]) == 0
    rows = list(csv.DictReader(open(log / "progress.csv")))
    assert [int(r["iter"]) for r in rows] == [0, 1, 2, 3]
    assert int(rows[-1]["total_steps"]) == 4 * 32 * 8
    pol = export_checkpoint(log / "latest.pt", tmp_path / "p.npz")
    assert isinstance(pol, NumpyPolicy) and pol.meta.raw["provenance"]["iteration"] == 3
