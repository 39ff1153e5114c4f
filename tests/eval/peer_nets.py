"""Small stand-in ONNX networks with the released peers' inputs, outputs and metadata.

The whole-body tracker stand-in has the same graph shape as the released one (a linear actor on
`obs`, and `time_step` -> cast -> squeeze -> clip -> gather of an embedded clip), declared batch
1, so the adapter is tested without the cache and without a network.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper


def _const(name: str, arr: np.ndarray) -> onnx.NodeProto:
    return helper.make_node("Constant", [], [name], value=numpy_helper.from_array(arr, name))


def _model(nodes, inputs, outputs, metadata: dict, path: Path) -> Path:
    graph = helper.make_graph(nodes, "stand_in", inputs, outputs)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=8)
    for k, v in metadata.items():
        p = model.metadata_props.add()
        p.key, p.value = k, json.dumps(v)
    onnx.save(model, str(path))
    return path


def _f32(name: str, *shape: int):
    return helper.make_tensor_value_info(name, TensorProto.FLOAT, list(shape))


def wbt_stand_in(
    path: Path, dof_names: list[str], kp: np.ndarray, clip: dict[str, np.ndarray], seed: int = 0
) -> Path:
    """A tracker stand-in: actions = obs @ W + b; `clip` arrays (T, d) are gathered at time_step."""
    rng = np.random.default_rng(seed)
    w = (0.05 * rng.standard_normal((154, 29))).astype(np.float32)
    b = (0.1 * rng.standard_normal(29)).astype(np.float32)
    t = len(clip["joint_pos"])
    nodes = [
        _const("W", w),
        _const("b", b),
        helper.make_node("Gemm", ["obs", "W", "b"], ["actions"]),
        helper.make_node("Cast", ["time_step"], ["ts_i"], to=TensorProto.INT64),
        _const("axis1", np.array([1], np.int64)),
        helper.make_node("Squeeze", ["ts_i", "axis1"], ["ts_s"]),
        _const("last", np.array(t - 1, np.int64)),
        helper.make_node("Clip", ["ts_s", "", "last"], ["ts_c"]),
    ]
    outputs = [_f32("actions", 1, 29)]
    for name in ("joint_pos", "joint_vel", "ref_pos_xyz", "ref_quat_xyzw"):
        arr = clip[name].astype(np.float32)
        nodes += [
            _const(f"c_{name}", arr),
            helper.make_node("Gather", [f"c_{name}", "ts_c"], [name]),
        ]
        outputs.append(_f32(name, 1, arr.shape[1]))
    meta = {"dof_names": list(dof_names), "kp": [float(x) for x in kp]}
    return _model(nodes, [_f32("obs", 1, 154), _f32("time_step", 1, 1)], outputs, meta, path)


def loco_stand_in(path: Path, dof_names: list[str], kp: np.ndarray, seed: int = 0) -> Path:
    """A walker stand-in: action = actor_obs @ W + b."""
    rng = np.random.default_rng(seed)
    w = (0.05 * rng.standard_normal((100, 29))).astype(np.float32)
    b = (0.1 * rng.standard_normal(29)).astype(np.float32)
    nodes = [
        _const("W", w),
        _const("b", b),
        helper.make_node("Gemm", ["actor_obs", "W", "b"], ["action"]),
    ]
    meta = {"dof_names": list(dof_names), "kp": [float(x) for x in kp]}
    return _model(nodes, [_f32("actor_obs", 1, 100)], [_f32("action", 1, 29)], meta, path)
