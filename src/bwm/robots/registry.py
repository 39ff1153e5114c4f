"""The robot registry: one explicit table of embodiments, with a duplicate check."""

from __future__ import annotations

from collections.abc import Callable

from bwm.robots.base import Robot
from bwm.robots.g1 import make_g1

_FACTORIES: dict[str, Callable[[], Robot]] = {}


def register_robot(name: str, factory: Callable[[], Robot]) -> None:
    """Register a factory that returns a fresh `Robot` under `name`."""
    if name in _FACTORIES:
        raise ValueError(f"robot {name!r} is already registered")
    _FACTORIES[name] = factory


def list_robots() -> list[str]:
    """Names of the registered robots."""
    return sorted(_FACTORIES)


def get_robot(name: str) -> Robot:
    """A fresh record of robot `name`."""
    if name not in _FACTORIES:
        raise KeyError(f"unknown robot {name!r}; registered: {', '.join(list_robots())}")
    return _FACTORIES[name]()


register_robot("g1", make_g1)
