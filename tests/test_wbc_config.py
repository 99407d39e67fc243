"""``WbcConfig`` checks its ranges when it is built, and ``mpc_wbc``'s whole-body overrides are checked the same way."""

from __future__ import annotations

from dataclasses import replace

import pytest
from pedibench.baselines.mpc_wbc_config import MpcWbcConfig
from pedibench.baselines.mpc_wbc_config import for_robot as mpc_for_robot
from pedibench.baselines.mpc_wbc_config import parse_arg as mpc_parse_arg
from pedibench.baselines.wbc_config import WbcConfig, for_robot
from pedibench.baselines.wbc_qp import parse_arg

from pedibench.cli import main
from pedibench.core.errors import PedibenchError, UnknownNameError
from pedibench.robots.model import load_robot


@pytest.mark.parametrize(
    "bad, message",
    [
        (dict(mu=-1.0), "wbc_qp setting mu=-1.0: must be finite and > 0"),
        (dict(f_min_n=float("nan")), "wbc_qp setting f_min_n=nan"),
        (dict(friction_min_mu=0.9), "friction_min_mu=0.9: must be <= mu=0.6"),
        (dict(foot_hold=False), "brace=true needs foot_hold=true"),
        (dict(com_ref="foo"), "unknown wbc_qp com_ref 'foo'"),
        (dict(drive_model="guess"), "unknown wbc_qp drive_model 'guess'"),
    ],
)
def test_a_config_out_of_range_fails_when_it_is_built(bad, message):
    with pytest.raises(PedibenchError, match=message.replace("(", r"\(").replace(")", r"\)")):
        WbcConfig(**bad)
    with pytest.raises(PedibenchError, match=message.replace("(", r"\(").replace(")", r"\)")):
        replace(WbcConfig(), **bad)


def test_every_preset_and_robot_scaling_builds():
    assert WbcConfig(foot_hold=False, brace=False).foot_hold is False
    go2 = load_robot("go2")
    assert for_robot(WbcConfig(), go2).reach_radius_m == pytest.approx(0.65 * go2.spec.length_scale, rel=1e-12)
    cfg = mpc_for_robot(MpcWbcConfig(), go2)
    assert cfg.wbc_walk3.reach_radius_m == pytest.approx(MpcWbcConfig().wbc_walk3.reach_radius_m * 0.62, rel=1e-12)
    assert parse_arg("osqp,mu=0.1").friction_estimate is False


def test_mpc_wbc_whole_body_overrides_are_checked_and_name_the_group_and_field():
    for arg, message in (
        ("wbc_reach.com_ref=foo", "mpc_wbc wbc_reach: unknown wbc_qp com_ref 'foo'"),
        ("wbc_reach.mu=-1", "mpc_wbc wbc_reach: wbc_qp setting mu=-1.0: must be finite and > 0"),
        ("wbc_walk.drive_model=guess", "mpc_wbc wbc_walk: unknown wbc_qp drive_model 'guess'"),
        ("wbc_walk3.observer_tau_s=0", "mpc_wbc wbc_walk3: wbc_qp setting observer_tau_s=0.0"),
        ("rough_spread_m=0", "mpc_wbc: rough_spread_m=0.0: expected a value > 0"),
    ):
        with pytest.raises(PedibenchError, match=message):
            mpc_parse_arg(arg)
    with pytest.raises(UnknownNameError, match="wbc_walk3.FIELD"):
        mpc_parse_arg("nope=1")
    cfg = mpc_parse_arg("wbc_walk.drive_model=identified,wbc_walk3.drive_model=identified,wbc_reach.drive_model=off")
    assert (cfg.wbc_walk.drive_model, cfg.wbc_walk3.drive_model, cfg.wbc_reach.drive_model) == (
        "identified",
        "identified",
        "off",
    )
    assert cfg.wbc_walk3 == replace(MpcWbcConfig().wbc_walk3, drive_model="identified")


def test_a_bad_whole_body_override_is_a_one_line_cli_error(capsys, tmp_path):
    code = main(["run", "stand_still", "--quick", "--out", str(tmp_path / "o"), "-c", "mpc_wbc:wbc_reach.mu=-1"])
    err = capsys.readouterr().err
    assert code == 2 and "wbc_reach: wbc_qp setting mu=-1.0" in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()
