"""Broken files in a results folder stop the CLI with one line naming the file, exit code 2 (no traceback)."""

import json

import pytest

from pedibench.cli import main
from pedibench.core.errors import ResultsFileError, read_json

BROKEN = '{"config": {"quick": true'  # a provenance.json cut off mid-write or mid-edit


def _run(capsys, *argv) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err


def _one_line(err: str, *parts: str) -> bool:
    return err.startswith("pedibench: error: ") and err.count("\n") == 1 and all(p in err for p in parts)


def _run_dir(root, name="close_range_tracking"):
    d = root / name
    d.mkdir(parents=True)
    (d / "results.jsonl").write_text("")
    return d


def test_plot_with_a_broken_provenance(capsys, tmp_path):
    d = _run_dir(tmp_path)
    (d / "provenance.json").write_text(BROKEN)
    code, err = _run(capsys, "plot", tmp_path)
    assert code == 2 and _one_line(err, str(d / "provenance.json"), "not valid JSON")


def test_plot_with_a_broken_oracles_file(capsys, tmp_path):
    d = _run_dir(tmp_path)
    (d / "provenance.json").write_text(json.dumps({"config": {"experiment": {}}}))
    (d / "oracles.json").write_text("[1, 2,")
    code, err = _run(capsys, "plot", tmp_path)
    assert code == 2 and _one_line(err, str(d / "oracles.json"), "not valid JSON")


def test_plot_with_a_broken_summary(capsys, tmp_path):
    d = tmp_path / "x"
    d.mkdir()
    (d / "summary.json").write_bytes(b"\xff\xfe not text")
    code, err = _run(capsys, "plot", tmp_path)
    assert code == 2 and _one_line(err, str(d / "summary.json"), "not valid JSON")


def test_run_into_a_folder_with_a_broken_provenance(capsys, tmp_path):
    d = _run_dir(tmp_path, "stand_still")
    (d / "provenance.json").write_text(BROKEN)
    code, err = _run(capsys, "run", "stand_still", "--quick", "--out", tmp_path, "--no-progress")
    assert code == 2 and _one_line(err, str(d / "provenance.json"))
    assert (d / "results.jsonl").read_text() == ""  # nothing was run into it
    assert (d / "provenance.json").read_text() == BROKEN  # nor was the file replaced


def test_read_json_error_carries_the_path(tmp_path):
    p = tmp_path / "summary.json"
    p.write_text("{")
    with pytest.raises(ResultsFileError) as e:
        read_json(p)
    assert e.value.path == str(p) and "not valid JSON" in e.value.reason
    p.write_text('{"a": [1]}')
    assert read_json(p) == {"a": [1]}


def test_video_with_a_negative_seed(capsys, tmp_path):
    """``run`` checked its seed; ``video`` passed it on to numpy, whose ValueError escaped as a traceback."""
    out = tmp_path / "v.gif"
    code, err = _run(capsys, "video", "close_range_tracking", "-c", "stand", "--seed", "-1", "--out", out)
    assert code == 2 and _one_line(err, "--seed -1: must be an integer in [0, 2^32)")
    assert not out.exists()


@pytest.mark.parametrize("seed", [-1, 2**32, True, 1.5])
def test_seed_error_carries_the_option_and_value(seed):
    from pedibench.core.errors import OptionRangeError, check_seed

    with pytest.raises(OptionRangeError) as e:
        check_seed(seed)
    assert (e.value.option, e.value.value) == ("--seed", seed)
    check_seed(2**32 - 1)
