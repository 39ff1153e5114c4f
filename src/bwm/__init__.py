"""bwm: GigaBrain-WBC-0.5, a Behavior World Model for humanoid whole-body control.

Subpackages follow DESIGN.md: ``robots`` (embodiments), ``motion`` (clips and formats),
``terrain`` (boxes and annotation), ``sim`` (MuJoCo C and MuJoCo Warp), ``env`` (the tracking
MDP), ``model`` (the network), ``filter`` and ``controller`` (the deployed step), ``train``,
``eval`` and ``deploy``. Importing ``bwm`` imports none of them.
"""

__version__ = "0.1.0"
