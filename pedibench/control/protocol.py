"""The controller protocol and the registry that finds controllers.

A controller never sees the simulator: it gets a ``RobotState`` and a target
(3,) m in the frame it declares, and returns a ``JointCommand``.

Controllers register through the ``pedibench.controllers`` entry-point group;
the value is a factory ``f(robot: RobotModel, arg: str | None) -> Controller``.
A name ``prefix:arg`` (e.g. ``onnx:policy.onnx``) calls factory ``prefix``
with ``arg``; a factory that needs one sets ``factory.requires_arg = True``, and one that takes none
refuses any (a ``PedibenchError`` naming the controller), so that a setting is never silently ignored.
Entry points whose import fails (a missing optional extra) are listed as
unavailable with the reason, not as errors.
"""

from __future__ import annotations

import importlib.metadata
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from pedibench.core.errors import PedibenchError, UnknownNameError
from pedibench.core.frames import Frame
from pedibench.core.state import JointCommand, RobotState
from pedibench.robots.model import RobotModel

ENTRY_POINT_GROUP = "pedibench.controllers"


@runtime_checkable
class Controller(Protocol):
    """What the episode runner drives.

    ``control_dt_s`` is the period between ``compute`` calls; None means every
    physics step (torque controllers such as the whole-body QP).

    Optional attribute ``fingerprint: str``: what the controller runs besides
    the code (e.g. a hash of a policy file). Results tables refuse to mix rows
    of one controller name made with different fingerprints.

    Optional attribute ``walks: bool`` (default False): the controller steps to
    targets out of its stance's reach. Task scenes that need walking
    (``backpack_transport``) run only controllers with ``walks = True``; the
    others are listed as not applicable there (``controller_walks``).
    """

    name: str
    target_frame: Frame
    control_dt_s: float | None

    def reset(self, robot: RobotModel, state: RobotState) -> None: ...

    def compute(self, state: RobotState, target: np.ndarray) -> JointCommand: ...


def controller_fingerprint(ctrl) -> str | None:
    """The controller's optional ``fingerprint`` (see ``Controller``), or None."""
    fp = getattr(ctrl, "fingerprint", None)
    return None if fp is None else str(fp)


def controller_walks(ctrl) -> bool:
    """The controller's optional ``walks`` declaration (see ``Controller``); False without one."""
    return bool(getattr(ctrl, "walks", False))


ControllerFactory = Callable[[RobotModel, "str | None"], Controller]


@dataclass(frozen=True)
class RegistryEntry:
    name: str
    source: str  # "builtin" or the entry point's value
    factory: ControllerFactory | None
    error: str | None  # why it could not be loaded


def _builtin() -> dict[str, ControllerFactory]:
    from pedibench.control.stand import make_stand

    return {"stand": make_stand}


def registry() -> dict[str, RegistryEntry]:
    """All controllers: built-ins plus entry points, loadable or not."""
    out = {n: RegistryEntry(n, "builtin", f, None) for n, f in _builtin().items()}
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in out:
            continue
        try:
            factory = ep.load()
            out[ep.name] = RegistryEntry(ep.name, ep.value, factory, None)
        except Exception as exc:  # noqa: BLE001 - missing extras must not break the registry
            out[ep.name] = RegistryEntry(ep.name, ep.value, None, f"{type(exc).__name__}: {exc}")
    return out


def available_controllers() -> list[str]:
    return sorted(n for n, e in registry().items() if e.factory is not None)


def make_controller(name: str, robot: RobotModel) -> Controller:
    """Build a registered controller; ``prefix:arg`` passes ``arg`` to the factory."""
    prefix, _, arg = name.partition(":")
    entries = registry()
    entry = entries.get(prefix)
    if entry is None:
        raise UnknownNameError("controller", name, available_controllers())
    if entry.factory is None:
        raise PedibenchError(f"controller {prefix!r} is registered but cannot load: {entry.error}")
    ctrl = entry.factory(robot, arg or None)
    if not isinstance(ctrl, Controller):
        raise PedibenchError(f"controller {name!r} does not implement the Controller protocol")
    return ctrl
