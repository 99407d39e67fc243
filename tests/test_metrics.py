import numpy as np
import pytest

from pedibench.harness import metrics


def test_tracking_and_final_error():
    t = np.arange(0, 1.01, 0.1)
    foot = np.zeros((11, 3))
    target = np.zeros((11, 3))
    target[:, 0] = np.linspace(1.0, 0.0, 11)
    err = metrics.tracking_error(foot, target)
    np.testing.assert_allclose(err, np.linspace(1, 0, 11))
    assert metrics.final_error(err, t, 0.2) == pytest.approx(np.mean([0.2, 0.1, 0.0]))


def test_stance_contact_reports_first_loss():
    t = np.arange(5) * 1.0
    c = np.ones((5, 4), bool)
    assert metrics.stance_contact(c, t, (0, 2, 3), 0.0) == (True, None, None)
    c[3, 2] = False
    c[4, 0] = False
    assert metrics.stance_contact(c, t, (0, 2, 3), 0.0) == (False, 2, 3.0)
    c[1, 1] = False  # swing foot leaving is fine
    assert metrics.stance_contact(c, t, (0, 2, 3), 3.5) == (False, 0, 4.0)


def test_displacement_height_and_slip():
    t = np.array([0.0, 1.0, 2.0])
    p = np.array([[0, 0, 0.5], [0.3, 0.4, 0.5], [0.1, 0.0, 0.45]])
    assert metrics.horizontal_displacement(p, t) == pytest.approx(0.5)
    assert metrics.horizontal_displacement(p, t, after_s=1.0) == pytest.approx(np.hypot(0.2, 0.4))
    assert metrics.height_change(p, t) == pytest.approx(0.05)
    feet = np.zeros((3, 4, 3))
    feet[2, 3, 1] = 0.02
    assert metrics.stance_foot_slip(feet, None, t, (0, 2, 3), 0.0) == pytest.approx(0.02)


def test_percentiles_ignore_nan():
    s = metrics.percentile_summary(np.array([1.0, 2.0, np.nan, 3.0]))
    assert s["mean"] == pytest.approx(2.0) and s["median"] == pytest.approx(2.0)
