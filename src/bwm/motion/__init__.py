"""Motion clips: the `Motion` record, formats, forward kinematics, resampling, corpora."""

from bwm.motion.motion import Motion

__all__ = ["Motion"]
