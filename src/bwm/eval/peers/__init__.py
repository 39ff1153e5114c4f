"""Built-in, external and bwm policies behind one interface (`PeerPolicy`), named by string.

`get_peer(name, num_envs)` with a name of `PEERS` ("hold", "stand", "holosoma-wbt",
"holosoma-wbt-fastsac", "holosoma-loco") or a checkpoint path returns a policy with
`reset(mask)` and `act(obs, robot, ref) -> (B, 29)` actions in bwm's action space, for
evaluation rollouts and as a DAgger teacher. `bwm data peers` fetches the external networks.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from bwm.errors import BwmInputError
from bwm.eval.peers.base import (
    ACTION_CLIP,
    HoldPeer,
    PeerPolicy,
    from_bwm_action,
    to_bwm_action,
)
from bwm.filter import R_SAFE
from bwm.robots import Robot, get_robot


def _wbt(robot: Robot, num_envs: int) -> PeerPolicy:
    from bwm.eval.peers.holosoma_wbt import HolosomaWbt

    return HolosomaWbt(robot, num_envs)


def _wbt_fastsac(robot: Robot, num_envs: int) -> PeerPolicy:
    from bwm.eval.peers.files import WBT_FASTSAC, peer_path
    from bwm.eval.peers.holosoma_wbt import HolosomaWbt

    # Trained with action scale 1.0 (its tanh bounds say so); the file does not record it.
    path = peer_path(WBT_FASTSAC)
    return HolosomaWbt(robot, num_envs, path, "holosoma-wbt-fastsac", action_scale=1.0)


def _loco(robot: Robot, num_envs: int) -> PeerPolicy:
    from bwm.eval.peers.holosoma_loco import HolosomaLoco

    return HolosomaLoco(robot, num_envs)


def _stand(robot: Robot, num_envs: int) -> PeerPolicy:
    from bwm.eval.peers.holosoma_loco import HolosomaStand

    return HolosomaStand(robot, num_envs)


PEERS: dict[str, Callable[[Robot, int], PeerPolicy]] = {
    "hold": lambda robot, n: HoldPeer(n),
    "stand": _stand,
    "holosoma-wbt": _wbt,
    "holosoma-wbt-fastsac": _wbt_fastsac,
    "holosoma-loco": _loco,
}
"""Peer name -> factory(robot, num_envs). Anything else `get_peer` is given is a checkpoint."""


def register_peer(name: str, factory: Callable[[Robot, int], PeerPolicy]) -> None:
    """Make `name` a peer; names are unique."""
    if name in PEERS:
        raise ValueError(f"peer {name!r} is already registered")
    PEERS[name] = factory


def is_peer_name(name: str) -> bool:
    """True for a registered peer name (a checkpoint path is not one)."""
    return str(name) in PEERS


def get_peer(
    name: str | Path, num_envs: int, robot: Robot | str = "g1", r_safe: float = R_SAFE
) -> PeerPolicy:
    """The policy `name` (a peer name or a checkpoint file) for `num_envs` environments.

    Args:
        name: A key of `PEERS` or the path of a `bwm train` checkpoint.
        num_envs: Batch size B.
        robot: The robot the environments simulate.
        r_safe: Safety radius of a BWM checkpoint's filter (inf: off).

    Raises:
        BwmInputError: When `name` is neither, or an external network is not fetched.
    """
    robot = get_robot(robot) if isinstance(robot, str) else robot
    if num_envs < 1:
        raise ValueError("num_envs must be >= 1")
    if is_peer_name(str(name)):
        return PEERS[str(name)](robot, num_envs)
    if not Path(name).is_file():
        raise BwmInputError(
            name,
            "is neither a peer name nor a checkpoint file",
            f"name one of {', '.join(PEERS)} or an existing checkpoint",
        )
    from bwm.eval.peers.checkpoint import CheckpointPeer

    return CheckpointPeer(name, num_envs, r_safe)


__all__ = [
    "ACTION_CLIP",
    "PEERS",
    "HoldPeer",
    "PeerPolicy",
    "from_bwm_action",
    "get_peer",
    "is_peer_name",
    "register_peer",
    "to_bwm_action",
]
