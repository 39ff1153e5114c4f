"""Human motion to G1 motion: a causal differential-IK retargeter (docs/retargeting.md).

Modules, bottom-up: `skeleton` (capture joints -> keypoints), `config` (weights, limits),
`targets` (link orientations from keypoints), `tasks` (stacked mink tasks), `checks` (bad
frames), `contact` (foot locks), `qp` (the limits and the IK's quadratic program, built in
place), `ik` (the `Retargeter`), `readers` (.npz, OMOMO .pt, .bvh),
`clip` (a whole capture), `quality` (sliding, penetration, distance to another retarget) and
`batch` (`bwm retarget`'s process pool). Importing this package loads none of them.
"""
