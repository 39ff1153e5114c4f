"""Embodiments: the `Robot` record, the registry, and the compiled model with name lookups."""

from bwm.robots.base import Robot
from bwm.robots.registry import get_robot, list_robots, register_robot

__all__ = ["Robot", "get_robot", "list_robots", "register_robot"]
