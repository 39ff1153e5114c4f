"""Automatic spatial terrain annotation (paper 3.3): from a motion to the boxes it used.

Stages, each a module of pure functions over arrays:

1. `sampling`: points on the collision capsules of the contact links, outward normals.
2. `replay`: kinematic replay; Savitzky-Golay positions, velocities, accelerations.
3. `contacts`: the per-sample state machine (normal / tangential speed, deceleration
   signature, drift or slide ends it, short contacts dropped).
4. `candidates`: floor band and down-facing supports dropped, 1 mm voxel deduplication.
5. `penetration`: the whole-body, whole-trajectory support-column test.
6. `clustering`: DBSCAN over the 40 degree / 10 cm affinity.
7. `fitting`: 1 cm oriented boxes, recursive splitting; then `surfaces`: one box per
   surface (coplanar touching parts merged), its top the median of its placements' lowest
   points under the penetration guard, at most `max_boxes` per clip.
8. `expansion`: penetration-safe lateral growth by bisection.

`pipeline.annotate` runs them; `config.AnnotateCfg` holds every number (paper numbers marked).
Where the paper leaves a choice open, the choice and its reason are documented where it is
made: which still samples of a link can touch (`hull_band_m`, `vertical_band_m`), how steep a
foot support may be, how a cluster's normal is estimated (`fitting.refined_normal`), sinking a
box that cuts the robot before shrinking it.
"""

from bwm.terrain.annotate.config import AnnotateCfg
from bwm.terrain.annotate.pipeline import AnnotateResult, annotate

__all__ = ["AnnotateCfg", "AnnotateResult", "annotate"]
