"""Training smoke tests: each trains a few 2-iteration runs of ``train --quick`` (1-2 s each on 2 cores)."""

import csv

import pytest


def test_quick_training_writes_resumable_checkpoints(tmp_path):
    pytest.importorskip("torch")
    from pedibench.learned.export_policy import export_checkpoint
    from pedibench.learned.policy import NumpyPolicy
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


def _quick_actor(log_dir, seed: int) -> dict:
    import torch
    from pedibench.learned.train import main

    assert main(["--quick", "--log-dir", str(log_dir), "--seed", str(seed)]) == 0
    return torch.load(log_dir / "latest.pt", weights_only=False, map_location="cpu")["actor_state_dict"]


def test_training_from_scratch_is_deterministic_under_a_seed(tmp_path):
    """The shipped policy is documented as ``train --iterations K --seed 0``: that claim needs this."""
    torch = pytest.importorskip("torch")
    a = _quick_actor(tmp_path / "a", 3)
    b = _quick_actor(tmp_path / "b", 3)
    c = _quick_actor(tmp_path / "c", 4)
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not torch.equal(a["mlp.0.weight"], c["mlp.0.weight"])


def test_a_resumed_run_continues_bit_for_bit(tmp_path):
    """Stopping and resuming (e.g. across sessions) must not change what a seed trains."""
    torch = pytest.importorskip("torch")
    from pedibench.learned.train import main

    straight, split = tmp_path / "straight", tmp_path / "split"
    ramp = ["--push-ramp-iters", "1"]  # full terrain from iteration 1: the resume crosses the end of the ramp
    assert main(["--quick", "--iterations", "4", "--log-dir", str(straight), *ramp]) == 0
    assert main(["--quick", "--log-dir", str(split), *ramp]) == 0
    assert main(["--quick", "--log-dir", str(split), "--resume", str(split / "latest.pt"), *ramp]) == 0
    a = torch.load(straight / "latest.pt", weights_only=False)
    b = torch.load(split / "latest.pt", weights_only=False)
    assert a["iter"] == b["iter"] == 3
    assert all(torch.equal(a["actor_state_dict"][k], b["actor_state_dict"][k]) for k in a["actor_state_dict"])
    rows = [list(csv.DictReader(open(d / "progress.csv"))) for d in (straight, split)]
    assert [r["err_mean_m"] for r in rows[0]] == [r["err_mean_m"] for r in rows[1]]


def test_resuming_an_older_checkpoint_relogs_its_later_iterations_once(tmp_path):
    pytest.importorskip("torch")
    from pedibench.learned.train import main

    log = tmp_path / "run"
    assert main(["--quick", "--iterations", "3", "--log-dir", str(log)]) == 0
    assert main(["--quick", "--log-dir", str(log), "--resume", str(log / "model_0.pt")]) == 0
    rows = list(csv.DictReader(open(log / "progress.csv")))
    assert [int(r["iter"]) for r in rows] == [0, 1, 2]
    assert all(float(r["err_mean_m"]) >= 0 and int(r["total_steps"]) > 0 for r in rows)


def test_a_fresh_run_into_a_used_log_dir_is_refused(tmp_path):
    pytest.importorskip("torch")
    from pedibench.learned.train import main

    assert main(["--quick", "--iterations", "1", "--log-dir", str(tmp_path)]) == 0
    before = (tmp_path / "progress.csv").read_text()
    with pytest.raises(SystemExit, match="--resume"):
        main(["--quick", "--iterations", "1", "--log-dir", str(tmp_path)])
    assert (tmp_path / "progress.csv").read_text() == before


def test_a_checkpoint_whose_snapshot_lacks_its_config_still_resumes_exactly(tmp_path):
    """The committed latest.pt predates snapshots carrying their config; its env_cfg stands in."""
    torch = pytest.importorskip("torch")
    from pedibench.learned.train import main

    straight, split = tmp_path / "straight", tmp_path / "split"
    assert main(["--quick", "--iterations", "4", "--log-dir", str(straight)]) == 0
    assert main(["--quick", "--log-dir", str(split)]) == 0
    ck = torch.load(split / "latest.pt", weights_only=False)
    del ck["env_snapshot"]["config"]
    torch.save(ck, split / "old_format.pt")
    assert main(["--quick", "--log-dir", str(split), "--resume", str(split / "old_format.pt")]) == 0
    a = torch.load(straight / "latest.pt", weights_only=False)["actor_state_dict"]
    b = torch.load(split / "latest.pt", weights_only=False)["actor_state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_a_branch_can_set_the_action_std_and_the_entropy_coefficient(tmp_path, monkeypatch):
    torch = pytest.importorskip("torch")
    import json

    from pedibench.learned.train import main

    base, branch = tmp_path / "base", tmp_path / "branch"
    assert main(["--quick", "--log-dir", str(base)]) == 0
    std0 = float(
        torch.load(base / "latest.pt", weights_only=False)["actor_state_dict"]["distribution.std_param"].mean()
    )
    args = ["--quick", "--log-dir", str(branch), "--resume", str(base / "latest.pt")]
    assert main([*args, "--set-action-std", "0.1", "--entropy-coef", "0.0"]) == 0
    std = torch.load(branch / "latest.pt", weights_only=False)["actor_state_dict"]["distribution.std_param"]
    assert abs(std0 - 0.3) < 0.01 and torch.all((std - 0.1).abs() < 0.005)  # set, then 2 small PPO steps
    assert json.loads((branch / "config.json").read_text())["ppo"]["algorithm"]["entropy_coef"] == 0.0
    # the branch's resume keeps its entropy coefficient without the flag, and refuses to set the std again
    from rsl_rl.algorithms import PPO

    seen = []
    update = PPO.update
    monkeypatch.setattr(PPO, "update", lambda self, *a, **k: seen.append(self.entropy_coef) or update(self, *a, **k))
    assert main(["--quick", "--log-dir", str(branch), "--resume", str(branch / "latest.pt")]) == 0
    assert seen == [0.0, 0.0]
    with pytest.raises(SystemExit, match="omits --set-action-std"):
        main(["--quick", "--log-dir", str(branch), "--resume", str(branch / "latest.pt"), "--set-action-std", "0.2"])
    with pytest.raises(SystemExit, match="needs --resume"):
        main(["--quick", "--log-dir", str(tmp_path / "fresh"), "--set-action-std", "0.1"])
    with pytest.raises(SystemExit, match="a std > 0"):
        main([*args, "--set-action-std", "0"])
    with pytest.raises(SystemExit, match="with --range-replay"):
        main(["--quick", "--log-dir", str(tmp_path / "fresh"), "--current-box-share", "0.5"])
