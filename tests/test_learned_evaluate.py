"""The far-range split by the policy's trained curriculum box."""

import numpy as np
import pytest

from pedibench.harness.results import ResultsTable, RowKey


def test_trained_box_split_sorts_targets_by_the_policy_level_box(tmp_path):
    from pedibench.learned.env import CurriculumConfig
    from pedibench.learned.evaluate import trained_box_split
    from pedibench.learned.policy import DEFAULT_POLICY_PATH, NumpyPolicy

    level = NumpyPolicy.load(DEFAULT_POLICY_PATH).meta.raw["provenance"]["curriculum_level"]
    box = CurriculumConfig().box(level)
    centre = (np.asarray(box.lo) + np.asarray(box.hi)) / 2
    far = np.asarray(box.hi) + 0.5  # outside on every axis, whatever the small frame offset
    table = ResultsTable(tmp_path / "results.jsonl")
    for i, (target, err, fallen) in enumerate([(centre, 0.02, False), (far, 0.9, False), (far, 0.3, True)]):
        metrics = {"final_error_m": err, "fallen": fallen}
        table.append(RowKey("far", "learned", "flat", i, 0), {"target": target.tolist(), "metrics": metrics})
    table.append(RowKey("far", "wbc_qp", "flat", 0, 0), {"target": centre.tolist(), "metrics": metrics})

    out = trained_box_split(tmp_path / "results.jsonl", DEFAULT_POLICY_PATH)
    assert out["curriculum_level"] == level
    assert out["inside"]["n"] == 1 and out["inside"]["mean_error_m"] == pytest.approx(0.02, abs=1e-12)
    assert out["outside"]["n"] == 2 and out["outside"]["fall_rate"] == pytest.approx(0.5, abs=1e-12)
    assert out["outside"]["mean_error_m"] == pytest.approx(0.9, abs=1e-12)  # fallen episodes excluded
