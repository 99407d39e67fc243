"""Errors that carry the data needed to act on them.

Every user-facing failure is a ``PedibenchError``; the CLI turns it into a
one-line message and a non-zero exit code.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np


class PedibenchError(Exception):
    """Base class for every error pedibench raises on purpose."""


class UnknownNameError(PedibenchError, KeyError):
    """A robot, controller, experiment or frame name that is not registered."""

    def __init__(self, kind: str, name: str, valid: Iterable[str]):
        self.kind = kind
        self.name = name
        self.valid = sorted(valid)
        super().__init__(f"unknown {kind} {name!r}; valid {kind}s: {', '.join(self.valid) or '(none)'}")

    def __str__(self) -> str:  # KeyError would repr() the message otherwise
        return self.args[0]


class InvalidTargetError(PedibenchError, ValueError):
    """A foot target that is not a finite (3,) vector in metres."""

    def __init__(self, target: object, reason: str):
        self.target = target
        self.reason = reason
        super().__init__(f"invalid foot target {target!r}: {reason}")


class TimingError(PedibenchError, ValueError):
    """A control period that is not a whole multiple of the physics step."""

    def __init__(self, physics_dt_s: float, control_dt_s: float):
        self.physics_dt_s = physics_dt_s
        self.control_dt_s = control_dt_s
        super().__init__(
            f"control period {control_dt_s} s is not a whole multiple of the physics step "
            f"{physics_dt_s} s (ratio {control_dt_s / physics_dt_s:.6g})"
        )


class ExperimentFileError(PedibenchError, ValueError):
    """A malformed experiment definition; ``path`` and ``field`` say where."""

    def __init__(self, path: str, field: str, reason: str):
        self.path = path
        self.field = field
        self.reason = reason
        where = f"{path}: {field}" if field else path
        super().__init__(f"{where}: {reason}")


class PolicyFileError(PedibenchError, ValueError):
    """A policy file that is corrupt or does not match the robot."""

    def __init__(self, path: str, reason: str):
        self.path = path
        self.reason = reason
        super().__init__(f"policy file {path}: {reason}")


class OptionRangeError(PedibenchError, ValueError):
    """A command-line value out of its range; ``option``, ``value`` and ``allowed`` (in words)."""

    def __init__(self, option: str, value: object, allowed: str):
        self.option = option
        self.value = value
        self.allowed = allowed
        super().__init__(f"{option} {value!r}: must be {allowed}")


class ResultsFileError(PedibenchError, ValueError):
    """A file of a results folder (provenance.json, summary.json, oracles.json) that cannot be read."""

    def __init__(self, path: str, reason: str):
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}")


class QPFailure(PedibenchError, RuntimeError):
    """A QP the solver could not solve; keeps the problem and the solver's answer."""

    def __init__(self, solver: str, status: str, problem: object = None, solution: object = None):
        self.solver = solver
        self.status = status
        self.problem = problem
        self.solution = solution
        super().__init__(f"QP solver {solver!r} failed: {status}")


def check_target(target: object, shape: tuple[int, ...] = (3,)) -> np.ndarray:
    """Return ``target`` as a float array of ``shape``, or raise ``InvalidTargetError``."""
    import numpy as np

    try:
        arr = np.asarray(target, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidTargetError(target, f"not numeric ({exc})") from None
    if arr.shape != shape:
        raise InvalidTargetError(target, f"shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidTargetError(target, "contains NaN or infinity")
    return arr


def check_seed(seed: object) -> None:
    """Refuse a seed numpy's generators do not take (``OptionRangeError``), before anything runs."""
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < 2**32:
        raise OptionRangeError("--seed", seed, "an integer in [0, 2^32)")


def read_json(path: str | Path) -> Any:
    """The JSON document in ``path``; one that is not valid UTF-8 JSON raises ``ResultsFileError``.

    Results folders are edited, merged and copied by hand; a broken file must stop a command with
    its name, not with a decoder traceback.
    """
    import json

    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ResultsFileError(str(path), "missing") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ResultsFileError(str(path), f"not valid JSON ({exc})") from None
