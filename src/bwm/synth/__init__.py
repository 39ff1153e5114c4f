"""Procedural G1 motions with known supports, for testing terrain annotation (paper 3.3).

`make_clip(kind, seed)` plans foot, pelvis and torso targets on the floor and on boxes, solves
them with mink IK on the robot's own model, and returns the clip with its true terrain and
label. Clips are cached on disk keyed by kind, seed and `SYNTH_VERSION`.
"""

from bwm.synth.clip import KINDS, SYNTH_VERSION, SynthClip, make_clip, make_clips

__all__ = ["KINDS", "SYNTH_VERSION", "SynthClip", "make_clip", "make_clips"]
