"""An in-process sim bridge (a thread) and a `DdsPlant` on loopback, for the DDS tests."""

from __future__ import annotations

import itertools
import os
import threading
import time
from contextlib import contextmanager

from bwm.deploy.dds.bridge import BridgeCfg, SimBridge
from bwm.deploy.dds.plant import DdsPlant
from bwm.deploy.dds.safety import SafetyCfg
from bwm.deploy.dds.simrobot import SimRobot
from bwm.deploy.dds.transport import DdsNode
from bwm.deploy.plant import SimPlant

_DOMAINS = itertools.count(100 + (os.getpid() % 50) * 2)


def fresh_domain() -> int:
    """A DDS domain no other test of this process used (loopback only)."""
    return next(_DOMAINS) % 230


@contextmanager
def bridge_thread(plant: SimPlant, **cfg):
    """A `SimBridge` serving `plant` in a thread until the block ends."""
    bridge = SimBridge(SimRobot(plant), BridgeCfg(**cfg))
    thread = threading.Thread(target=bridge.run, daemon=True)
    thread.start()
    try:
        yield bridge
    finally:
        bridge.stop()
        thread.join(5.0)


def dds_plant(robot, scene, domain_id: int, dry_run: bool = False, **safety) -> DdsPlant:
    """A `DdsPlant` on loopback in `domain_id`."""
    node = DdsNode("lo", domain_id)
    return DdsPlant(robot, scene, node, SafetyCfg(**safety), dry_run=dry_run)


def wait_for(predicate, timeout_s: float = 5.0) -> bool:
    """Poll `predicate` every 5 ms until it holds or `timeout_s` passed."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return bool(predicate())
